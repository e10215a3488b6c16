# What every command that localizes shares. The defaults list reads as the method's table of contents.
defaults:
  - dataset: benchmark
  - features: [rootsift]          # a list: RootSIFT is the paper's SIFT (section 4); features=[rootsift,r2d2_paper] its hybrid
  - matcher: mutual_nn            # default matcher; each feature may override options under `matcher:`
  - retrieval: auto              # synthetic world: NetVLAD (semloc's model); real photos: DenseVLAD (no weights)
  - segmentation: auto           # synthetic world: semloc's segmenter; real photos: Cityscapes ESPNetv2
  - map: mvs                     # the map from the images (map=depth reads DATASET/depth/: on a synthetic world, ground truth)
  - solver: weighted_ransac       # the final pose
  - solver@temp_solver: poselib   # the temporary pose per retrieved image (for its semantic score)
  - scorer: image_consistency     # semantic weights of the matches: per retrieved image (the paper) or per match
  - executor: local               # where per-query work runs: worker processes on this machine (workers=auto: every core)
  - localize_defaults@localize    # the query half's options (core/localization/conf.py)
  - _self_
  - pipeline: default             # last: a pipeline file overrides any key above (semantic, localize, ...)

seed: 0                   # every random choice (RANSAC, codebooks) derives from it
semantic: true            # false = the paper's "without semantic" ablation (uniform RANSAC sampling)
device: cpu               # cpu | cuda | auto, for the learned components
num_threads: null         # torch threads; null = torch's default
weights: auto             # auto: synth on a synthetic world, else default | default: each component's weights
                          # option | synth: semloc's models trained on synthetic worlds for every learned component
                          # that has one (NetVLAD; README "Shipped models")

# localize: the query half's options; their defaults and what each means: core/localization/conf.py
# (LocalizeConf), composed from the defaults list above; a pipeline file or the command line sets keys of it.

evaluate:                 # the evaluation's thresholds; null/{} = the benchmark's (and DATASET/thresholds.txt's, if any)
  thresholds: null        # for every condition, e.g. [[0.01,1],[0.02,2],[0.05,5]] ([position in scene units, degrees] x3)
  thresholds_by_condition: {}   # per condition (exact or prefix), e.g. +evaluate.thresholds_by_condition.night=[[0.5,2],[1,5],[5,10]]
