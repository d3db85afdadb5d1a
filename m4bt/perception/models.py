"""The traversability model: chosen by name in the configuration, built by one factory.

``traversability.model`` names the model; :func:`build_traversability_model` builds it for the
pipeline and the simulator's reference map alike. A new model registers a factory under its name
(:func:`register_traversability_model`) and is then selected by config alone: the pipeline and the
backends only see :class:`TraversabilityModel`. The shipped model is ``"cnn"``, the thesis's
network (:class:`~m4bt.perception.traversability.TraversabilityEstimator`) with its incremental
and ONNX Runtime paths.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import torch

from m4bt.config import ConfigError, PerceptionConfig, TraversabilityConfig
from m4bt.perception.device import resolve_device
from m4bt.perception.traversability import TraversabilityEstimator


class TraversabilityModel(Protocol):
    """What the pipeline and the backends need from a traversability model.

    A model trained with both classes weighted equally may also have ``traversable_prior`` (the
    traversable fraction of its training data, in (0, 1), or None): the pipeline then writes the
    costmap from its T corrected to that prior (``perception.prior_correction``); the shipped CNN
    has it from its weights file. A model without it is written as it is."""

    device: torch.device
    """Where the model runs; its results are on this device."""

    def infer(
        self,
        elevation: torch.Tensor,
        valid: torch.Tensor,
        changed: torch.Tensor | None = None,
        previous: torch.Tensor | None = None,
        wanted: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """T in [0, 1] (H, W) for an elevation layer (H, W, metres, NaN unknown) and its known mask;
        NaN unknown.

        ``changed`` (H, W) bool, when given, marks the cells whose elevation or known state
        changed since the map that gave ``previous`` (the model's last result, same cell frame).
        A model may use them to recompute only what those cells reach, or ignore them.
        ``wanted`` (H, W) bool, when given, marks the cells whose T the caller reads (the
        costmap's crop, ``perception.traversability_area``); a model may leave the others NaN,
        or compute them anyway.
        """
        ...


def costmap_prior(model: TraversabilityModel, config: PerceptionConfig) -> float | None:
    """The prior that the costmap's T is corrected to (``perception.prior_correction``): the
    model's ``traversable_prior`` when it has one and the correction is on, else None (the model's
    T as it is). The pipeline and the simulator's reference map both ask here."""
    prior = getattr(model, "traversable_prior", None)
    return prior if config.prior_correction and isinstance(prior, float) else None


TraversabilityModelFactory = Callable[[TraversabilityConfig, torch.device], TraversabilityModel]
"""Builds a model from the traversability config on a resolved device."""

_FACTORIES: dict[str, TraversabilityModelFactory] = {}


def register_traversability_model(name: str, factory: TraversabilityModelFactory) -> None:
    """Make ``factory`` the model that ``traversability.model: <name>`` selects."""
    if name in _FACTORIES:
        raise ValueError(f"a traversability model named {name!r} is registered already")
    _FACTORIES[name] = factory


def traversability_model_names() -> tuple[str, ...]:
    """The names ``traversability.model`` may take, sorted."""
    return tuple(sorted(_FACTORIES))


def build_traversability_model(
    config: TraversabilityConfig, device: torch.device | str | None = None
) -> TraversabilityModel:
    """The model that ``config.model`` names, on ``device`` (None or 'auto': CUDA when available).

    An unknown name is bad input (:class:`~m4bt.config.ConfigError`): ``m4bt run`` reports it
    without a traceback, exit status 2.
    """
    factory = _FACTORIES.get(config.model)
    if factory is None:
        raise ConfigError(
            f"traversability.model must be one of {traversability_model_names()}, not {config.model!r}"
        )
    return factory(config, resolve_device(device))


def _shipped_cnn(config: TraversabilityConfig, device: torch.device) -> TraversabilityModel:
    """The thesis's CNN with the weights that ``config`` names (or the shipped ones)."""
    return TraversabilityEstimator(config, device)


register_traversability_model("cnn", _shipped_cnn)
