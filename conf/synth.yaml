# semloc synth preset=tiny|default seed=0 out=DIR
preset: tiny              # tiny: ~20 db + 12 queries at 320x240 (tests); default: ~120 + 60 at 640x480 (demo); large: 5,784 + 60 (scaling; hours to render)
seed: 0                   # the same seed gives identical files
out: ???
overwrite: false          # replace a non-empty out folder
night: null               # the night condition: null = the calibrated night; night_v1 = worlds before format 3
grid: null                # also write a picture grid of one place (db/day/dusk/night/snow/fog, depth, labels)
