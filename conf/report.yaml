# semloc report RESULTS [out=DIR]   (RESULTS: a localize/demo/compare output folder; writes DIR/index.html)
results: ???              # a folder with results.json, or whose sub-folders (results/<name>/) hold one
out: null                 # the report folder; null = RESULTS/report
dataset: null             # the dataset (images, ground truth); null = the one results.json names
map_dir: null             # the map (its semantic points); null = the one results.json names
top_k: 10                 # retrieved database images shown per query
max_queries: null         # per run, the first N queries in the page's order (failures first); null = all
max_side: 640             # longer side of the per-query pictures in px (never enlarged)
thumb_width: 200          # width of the query and database thumbnails in px
