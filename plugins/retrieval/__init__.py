"""Built-in retrieval plugins."""
