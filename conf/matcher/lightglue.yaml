# LightGlue (Lindenberger et al. 2023) for every feature kind of the run: features=[disk] matcher=lightglue
# (matcher.features=aliked for ALIKED). One kind among others: features.LABEL.matcher={name: lightglue, ...}.
# every option and its default: plugins/features/lightglue.py (LightGlue.Conf)
defaults:
  - /_defaults/matcher/lightglue@_here_
  - _self_
name: lightglue
weights: ${oc.env:SEMLOC_DISK_LIGHTGLUE_WEIGHTS,official:disk_lightglue}
