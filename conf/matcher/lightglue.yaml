# LightGlue (Lindenberger et al. 2023) for every feature kind of the run: features=[disk] matcher=lightglue
# (matcher.features=aliked for ALIKED). One kind among others: features.LABEL.matcher={name: lightglue, ...}.
name: lightglue
features: disk
weights: ${oc.env:SEMLOC_DISK_LIGHTGLUE_WEIGHTS,official:disk_lightglue}
