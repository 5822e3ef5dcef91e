"""Accessors of the step loop's value lists: store or fetch named values in a slave's
attributes with one dictionary subscript per value.

A master sets and gets the same lists of value references at every step. For such a list,
:class:`Accessors` gives a function generated for its names (as ``collections.namedtuple``
generates its methods): ``attributes["Vp"], attributes["Vy"] = values`` is one unpacking and
two stores, where a loop over ``zip(names, values)`` or ``dict.update`` costs about three
times as much per value (docs/performance.md has the counts).
"""
from __future__ import annotations

from functools import lru_cache
from typing import Any, Callable

Store = Callable[[dict[str, Any], list[Any]], None]
Fetch = Callable[[dict[str, Any]], list[Any]]

MAX_LISTS = 64
"""Distinct value-reference lists kept per slave: a host that sets many different lists
still gets correct values, through the slower checked path, without unbounded memory."""


def _compile(source: str, name: str) -> Callable:
    namespace: dict[str, Any] = {}
    exec(source, namespace)  # noqa: S102 - the source is built from variable names only
    return namespace[name]


@lru_cache(maxsize=None)  # one function per list of names, shared by the instances
def store_function(names: tuple[str, ...]) -> Store:
    """``store(attributes, values)``: ``attributes[names[i]] = values[i]`` for every i.

    Raises ValueError (from the unpacking, before anything is stored) when ``values`` has
    not exactly one value per name.
    """
    targets = "".join(f"attributes[{name!r}], " for name in names) or "()"
    return _compile(f"def store(attributes, values):\n    {targets} = values\n", "store")


@lru_cache(maxsize=None)
def fetch_function(names: tuple[str, ...]) -> Fetch:
    """``fetch(attributes)``: the list ``[attributes[name] for name in names]``."""
    items = ", ".join(f"attributes[{name!r}]" for name in names)
    return _compile(f"def fetch(attributes):\n    return [{items}]\n", "fetch")


class Accessors:
    """Store and fetch functions by value-reference list, generated on first use.

    Parameters
    ----------
    make : callable
        :func:`store_function` or :func:`fetch_function`.
    """

    def __init__(self, make: Callable[[tuple[str, ...]], Callable]) -> None:
        self._make = make
        self._by_vrs: dict[tuple[int, ...], Callable] = {}

    def get(self, vrs: list[int], names: dict[int, str]) -> Callable | None:
        """The function for the variables ``names[vr]`` of ``vrs``; None when ``MAX_LISTS``
        other lists are kept already."""
        key = tuple(vrs)
        function = self._by_vrs.get(key)
        if function is None and len(self._by_vrs) < MAX_LISTS:
            function = self._by_vrs[key] = self._make(tuple(names[vr] for vr in key))
        return function
