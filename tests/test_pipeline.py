"""semloc.pipeline: the two halves of the method for scripts, as the modules define them."""
from __future__ import annotations

import semloc.pipeline as P
from semloc.core.io import results
from semloc.core.localization import localizer
from semloc.core.mapping import build, parts


def test_the_facade_is_the_halves_own_functions():
    assert P.build_map is build.build_map and P.Localizer is localizer.Localizer
    assert P.write_results is results.write_results and P.part_hashes is parts.part_hashes
    assert set(P.__all__) == {n for n in dir(P) if not n.startswith("_") and n != "annotations"}
