# No segmentation: the map's points stay unlabelled and nothing is removed as dynamic. For runs with
# semantic=false localize.drop_dynamic_matches=false (build-map picks it by itself for such a run).
name: none
