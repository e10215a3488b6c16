"""Built-in plugins. Each module registers its components through the hooks in semloc.core.hookspecs."""
