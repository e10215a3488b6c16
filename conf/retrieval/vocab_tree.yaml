# Vocabulary tree over RootSIFT (Nister & Stewenius 2006), TF-IDF, spatial re-ranking of the top 30.
# every option and its default: plugins/retrieval/vocab_tree.py (VocabTree.Conf)
defaults:
  - /_defaults/retrieval/vocab_tree@_here_
  - _self_
name: vocab_tree
seed: ${seed}
