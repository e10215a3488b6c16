"""The hookspec module is the contract: every kind has a documented hook, and nothing else is there."""
import inspect

from semloc.core import hookspecs
from semloc.core.interfaces import KINDS


def specs():
    return {n: f for n, f in vars(hookspecs).items() if n.startswith("semloc_") and inspect.isfunction(f)}


def test_one_documented_hook_per_kind():
    assert set(specs()) == {f"semloc_register_{kind}" for kind in KINDS}
    for name, func in specs().items():
        assert func.__doc__ and KINDS[name.removeprefix("semloc_register_")].__name__ in func.__doc__, name
        assert list(inspect.signature(func).parameters) == ["register"]


def test_every_interface_has_at_most_two_abstract_methods():
    for kind, iface in KINDS.items():
        assert 1 <= len(iface.__abstractmethods__) <= 2, (kind, iface.__abstractmethods__)
