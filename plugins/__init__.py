"""Built-in plugins. Each module registers its components through the hooks in semloc.core.hookspecs."""


def warm_kernels() -> None:
    """Compile every numba kernel the commands call, with the one signature each is called with (or load it
    from numba's cache): install.sh runs this, so that no worker compiles in its first query or image.
    tests/test_install_warmup.py checks that build-map and localize then add no cache file."""
    from semloc.plugins.features import matchers
    from semloc.plugins.mapping.mvs import kernel
    from semloc.plugins.solvers import kernels

    kernels.warm()
    matchers.warm()
    kernel.warm()
