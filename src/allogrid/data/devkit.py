"""The nuScenes devkit, imported without the scikit-learn import it does not need here.

`nuscenes.nuscenes` imports ``sklearn.metrics`` at module level for one rendering helper
(the distance matrix of ``NuScenes.render_egoposes_on_map``), and importing scikit-learn
takes about 2 s on the 2-core machine (it pulls in SciPy's statistics). That is a third of
the start-up of every job that reads a dataroot (`allogrid data`, and `allogrid grids` once
per scene), and no stage of the pipeline calls the helper. So while the devkit loads,
``sklearn`` and ``sklearn.metrics`` are stand-ins that import the real package the first
time one of their attributes is used: the devkit's rendering helper still works, and any
later ``import sklearn`` gets the real package, since the stand-ins are taken out of
``sys.modules`` as soon as the devkit is in.
"""

from __future__ import annotations

import importlib
import sys
import types

DEFERRED = ("sklearn", "sklearn.metrics")


class _Deferred(types.ModuleType):
    """A module that becomes the real one on first attribute use."""

    def __getattr__(self, attr: str):
        _drop_stand_ins()  # the real import must not find a stand-in, parent or child
        real = importlib.import_module(self.__name__)
        try:
            value = getattr(real, attr)
        except AttributeError:  # a submodule the package does not import itself
            value = importlib.import_module(f"{self.__name__}.{attr}")
        setattr(self, attr, value)
        return value


def _drop_stand_ins() -> None:
    for name in DEFERRED:
        if isinstance(sys.modules.get(name), _Deferred):
            del sys.modules[name]


def nuscenes_class():
    """``nuscenes.nuscenes.NuScenes``, imported with scikit-learn deferred."""
    if "nuscenes.nuscenes" not in sys.modules:
        for name in DEFERRED:
            sys.modules.setdefault(name, _Deferred(name))
        try:
            importlib.import_module("nuscenes.nuscenes")
        finally:
            _drop_stand_ins()
    return sys.modules["nuscenes.nuscenes"].NuScenes
