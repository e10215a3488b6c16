# Vocabulary tree over RootSIFT (Nister & Stewenius 2006), TF-IDF, spatial re-ranking of the top 30.
name: vocab_tree
branching: 10
depth: 3
rerank: 30
seed: ${seed}
