"""Model registry: a lower-case name -> architecture mapping behind one :func:`create_model` factory.

Architectures register themselves with the :func:`register` decorator when their module is imported;
:func:`create_model` imports the built-in modules first, so ``create_model("dsunet")`` always works."""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Callable, TypeVar

import torch.nn as nn

from bulletdrive.errors import BadInput

_BUILTIN_MODULES = ("bulletdrive.models.unet", "bulletdrive.models.dsunet")


@dataclass(frozen=True)
class ModelInfo:
    """What the registry knows about one architecture."""

    name: str
    factory: Callable[..., nn.Module]
    output: str
    """``"sigmoid"`` (1 channel, lane probability = sigmoid(logit)) or ``"softmax"`` (2 channels, lane
    probability = softmax(logits)[1])."""
    paper: dict
    """The paper's figures for this architecture (``conv_layers``, ``params_m``, ``macs_g``); empty if none."""


_REGISTRY: dict[str, ModelInfo] = {}
F = TypeVar("F", bound=Callable[..., nn.Module])


def register(name: str, *, output: str, paper: dict | None = None) -> Callable[[F], F]:
    """Class/function decorator adding an architecture under ``name`` (lower case, unique)."""
    if name != name.lower():
        raise ValueError(f"model names are lower case: {name!r}")
    if output not in ("sigmoid", "softmax"):
        raise ValueError(f"output must be 'sigmoid' or 'softmax', got {output!r}")

    def deco(factory: F) -> F:
        if name in _REGISTRY and _REGISTRY[name].factory is not factory:
            raise ValueError(f"model {name!r} is already registered")
        _REGISTRY[name] = ModelInfo(name, factory, output, dict(paper or {}))
        return factory

    return deco


def _load_builtins() -> None:
    for mod in _BUILTIN_MODULES:
        importlib.import_module(mod)


def list_models() -> list[str]:
    """Names of the registered architectures, sorted."""
    _load_builtins()
    return sorted(_REGISTRY)


def model_info(name: str) -> ModelInfo:
    """Registry entry of ``name``; BadInput listing the known names if unknown."""
    _load_builtins()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise BadInput(f"unknown model {name!r}; known models: {', '.join(sorted(_REGISTRY))}") from None


def create_model(name: str, **kw) -> nn.Module:
    """Build architecture ``name`` with keyword arguments ``kw`` (see each architecture's signature)."""
    info = model_info(name)
    try:
        return info.factory(**kw)
    except TypeError as e:
        raise BadInput(f"model {name!r}: bad arguments {sorted(kw)}: {e}") from None
