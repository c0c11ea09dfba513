"""The models compute can run, by name, imported only when asked for.

A model is a class ``Model(product)`` with ``predict(rack, kin) -> Prediction`` and an
integer ``REVISION``.
The import is lazy so that a model still being written (or needing a heavy
dependency) never stops the others: its name stays in the registry and asking
for it says why it cannot be had.
"""

from __future__ import annotations

import importlib
import inspect
from typing import Callable

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import Product
from rackqc.physics.geometry import RackGeometry
from rackqc.physics.prediction import Prediction

#: Model name -> "module:Class".
REGISTRY = {
    "analytical": "rackqc.physics.analytical:AnalyticalModel",
    "multibody": "rackqc.physics.multibody:MultibodyModel",
}

#: predict(rack, kinematics, test) -> Prediction, for one product.
Predictor = Callable[[RackGeometry, Kinematics, str], Prediction]


class ModelUnavailable(RuntimeError):
    """A registered model that cannot be imported, or a name that is not registered."""


def model_class(name: str) -> type:
    if name not in REGISTRY:
        raise ModelUnavailable(f"unknown model {name!r} (registered: {', '.join(REGISTRY)})")
    module_name, class_name = REGISTRY[name].split(":")
    try:
        return getattr(importlib.import_module(module_name), class_name)
    except Exception as exc:  # noqa: BLE001 - any failure to import means "not available", with its reason
        raise ModelUnavailable(f"model {name!r} is not available: {REGISTRY[name]} could not be imported "
                               f"({type(exc).__name__}: {exc})") from exc


def model_revision(name: str) -> dict:
    """What the named model's predictions depend on besides their inputs: its ``REVISION``
    (bumped when a change of its physics or numerics changes its outputs) and its constructor's
    defaults, which compute uses. Part of every prediction's input hash, so a store computed by
    an older model is recomputed once."""
    cls = model_class(name)
    defaults = {p.name: p.default for p in inspect.signature(cls).parameters.values()
                if p.default is not inspect.Parameter.empty}
    return {"revision": getattr(cls, "REVISION", 0), "defaults": defaults}


def unavailable(names: list[str]) -> dict[str, str]:
    """Name -> why it cannot be had, for those of ``names`` that cannot."""
    out = {}
    for name in names:
        try:
            model_class(name)
        except ModelUnavailable as exc:
            out[name] = str(exc)
    return out


def predictor(name: str, product: Product) -> Predictor:
    """The named model for one product, as a function of the rack, the run's motion and its test."""
    model = model_class(name)(product)
    # A model that knows which side drives (the multibody one: in a pinion-drive test the
    # rack is free) is told the test; the analytical one predicts both tests alike.
    if "drive" in inspect.signature(model.predict).parameters:
        return lambda rack, kin, test: model.predict(rack, kin, drive=test)
    return lambda rack, kin, test: model.predict(rack, kin)
