"""Designs kept by the parameter values they are made from.

A population's drives differ in a few drawn values (an actuator's stiffness, its mass), and most
of what each drive's designs are made of does not depend on them: the force chain's filters, the
accelerometers' low-pass, the servo's realization.  A design made once for its exact inputs and
given again to every later request with the same inputs is the design made anew, to the last bit:
the same function of the same floats.  So a population can reuse it without its statistics
depending on which process made what, or in which order.

The key is the inputs themselves (:func:`params_key`); a design kept here is read-only
(:func:`read_only`), so a caller that would edit it in place fails at once instead of changing
the next drive's.
"""
from __future__ import annotations

import dataclasses
import json

import numpy as np


def params_key(params: dict) -> tuple:
    """A key of a node's parameters for what is designed from them: the parameters, sorted, each
    with its type (an int is not its float, a bool not its int); a list as a tuple of its items.
    Equal keys, equal values, to the sign of a zero (0.0 and -0.0 share a design: every design
    takes them alike).  Values of other kinds (an array, a list of lists) make it their JSON
    text.  A tuple costs half of the JSON text, and a run asks for nine (docs/performance.md)."""
    try:
        key = tuple(sorted((k, v.__class__, tuple(v) if v.__class__ is list else v) for k, v in params.items()))
        hash(key)
        return key
    except TypeError:               # an unhashable value: an array, a list of lists
        return (json.dumps(params, sort_keys=True, default=repr),)


def subset_key(params: dict, prefixes: tuple[str, ...]) -> tuple:
    """:func:`params_key` of the parameters whose names start with one of ``prefixes`` (the ones a
    design reads: its key must hold every one of them, and the tests check that it does)."""
    return params_key({k: v for k, v in params.items() if k.startswith(prefixes)})


def read_only(design):
    """``design`` with its arrays made read-only: an array, a tuple of them, or a dataclass whose
    fields are arrays (a :class:`hdd_plant.lti.StateSpace`); other values as they are."""
    if isinstance(design, np.ndarray):
        design.setflags(write=False)
    elif isinstance(design, tuple):
        for item in design:
            read_only(item)
    elif dataclasses.is_dataclass(design):
        for field in dataclasses.fields(design):
            read_only(getattr(design, field.name))
    return design


class DesignMemo:
    """The last ``size`` designs of one kind, by their key: :meth:`get` gives the kept one or makes
    it.  ``hits`` and ``misses`` count the requests, for the benchmark's account of reuse."""

    def __init__(self, name: str, size: int = 64):
        self.name, self.size = name, size
        self._kept: dict = {}
        self.hits = self.misses = 0

    def get(self, key, make):
        """The design of ``key``: the kept one, or ``make()`` kept read-only (the most recent last,
        the oldest dropped past ``size``)."""
        design = self._kept.pop(key, None)
        if design is None:
            self.misses += 1
            design = read_only(make())
        else:
            self.hits += 1
        self._kept[key] = design
        while len(self._kept) > self.size:
            del self._kept[next(iter(self._kept))]
        return design

    def clear(self) -> None:
        self._kept.clear()
        self.hits = self.misses = 0
