# semloc synth preset=tiny|default seed=0 out=DIR
preset: tiny
seed: 0
out: ???
