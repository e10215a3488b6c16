# The retrieval of a user who has only images: on a synthetic world (DATASET/synthetic.json) NetVLAD with the
# model semloc trained on synthetic worlds (retrieval=netvlad_synth), on real photos DenseVLAD (needs no weights;
# retrieval=netvlad with its Pitts30K weights is the paper's). Resolved when the config is composed and recorded
# in results.json (provenance.auto).
name: auto
