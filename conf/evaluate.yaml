# semloc evaluate dataset.path=DATASET out=RESULTS   (reads RESULTS/poses.txt, writes RESULTS/eval.json)
defaults:
  - dataset: benchmark
  - _self_
out: ???

evaluate:                 # the evaluation's thresholds; null/{} = the benchmark's (and DATASET/thresholds.txt's, if any)
  thresholds: null        # for every condition, e.g. [[0.01,1],[0.02,2],[0.05,5]] ([position in scene units, degrees] x3)
  thresholds_by_condition: {}   # per condition (exact or prefix), e.g. +evaluate.thresholds_by_condition.night=[[0.5,2],[1,5],[5,10]]
