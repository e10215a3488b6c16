"""Built-in semantic scorers: per retrieved image (the paper) and per match (Toft et al. 2018)."""
