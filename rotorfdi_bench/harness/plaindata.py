"""Plain-data form of object graphs of the package's classes (the fit cache's codec).

:func:`encode_state` turns a fitted detector (or its parameters) into a JSON tree and a
list of numpy arrays, :func:`decode_state` builds it again, creating only classes of the
package (or one class the caller names); see :mod:`.fit_cache` for what a graph may
hold. :func:`_pack` / :func:`_unpack` put the arrays into one byte buffer and back.
"""

from __future__ import annotations

import copyreg
import importlib
import math
import re

import numpy as np

__all__ = ["NotCacheable", "encode_state", "decode_state"]

#: Module prefix of the classes an entry may name.
_PACKAGE_PREFIX = "rotorfdi_bench."
#: The layers whose classes an entry may name: the library below the harness. Importing
#: one of their modules only defines things; ``cli`` (its ``__main__`` runs the command),
#: ``harness``, ``paper`` and ``envs`` are never imported on an entry's word.
_DECODABLE_LAYERS = ("utils", "physics", "sim", "episodes", "detectors")
#: A module path: identifiers separated by dots (no relative or odd names).
_MODULE_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")
#: numpy dtype kinds an entry may hold (numbers, booleans, strings; never objects).
_ARRAY_KINDS = frozenset("biufcSU")


class NotCacheable(Exception):
    """The object (a detector, its parameters or its state) has no plain-data form."""


def _class_ref(cls: type) -> str:
    qual = cls.__qualname__
    if "<" in qual:  # a class defined inside a function cannot be found again by name
        raise NotCacheable(f"local class {cls.__module__}.{qual}")
    return f"{cls.__module__}:{qual}"


class _Encoder:
    """One encoding: JSON nodes, the arrays, and a memo that keeps shared objects shared."""

    def __init__(self, extra_class: type | None):
        self.arrays: list[np.ndarray] = []
        self.memo: dict[int, tuple[int, object]] = {}  # id -> (node number, the object)
        self.extra_ref = None if extra_class is None else _class_ref(extra_class)

    def _allowed(self, cls: type) -> str:
        ref = _class_ref(cls)
        if not (_decodable_module(cls.__module__) or ref == self.extra_ref):
            raise NotCacheable(f"an instance of {cls.__module__}.{cls.__qualname__} "
                               "(not a class of the package's library layers)")
        return ref

    def _number(self, obj) -> int:
        n = len(self.memo)
        self.memo[id(obj)] = (n, obj)  # the object is kept alive: its id stays unique
        return n

    def _array(self, arr: np.ndarray) -> int:
        if arr.dtype.kind not in _ARRAY_KINDS or arr.dtype.fields is not None:
            raise NotCacheable(f"an array of dtype {arr.dtype}")
        self.arrays.append(arr)
        return len(self.arrays) - 1

    def encode(self, obj, depth: int = 0):
        if depth > 200:
            raise NotCacheable("object graph nested more than 200 levels")
        t = type(obj)
        if obj is None or t is bool or t is str:
            return obj
        if t is int:
            return obj
        if t is float:
            return obj if math.isfinite(obj) else {"F": repr(obj)}
        if t is complex:
            return {"C": [self.encode(obj.real), self.encode(obj.imag)]}
        if isinstance(obj, np.generic) and t.__module__ == "numpy":
            return {"S": self._array(np.asarray(obj))}
        held = self.memo.get(id(obj))
        if held is not None:
            return {"R": held[0]}
        if t is np.ndarray:
            return {"A": self._array(obj), "n": self._number(obj)}
        if t is list:
            n = self._number(obj)
            return {"L": [self.encode(v, depth + 1) for v in obj], "n": n}
        if t is tuple:
            n = self._number(obj)
            return {"T": [self.encode(v, depth + 1) for v in obj], "n": n}
        if t is dict:
            n = self._number(obj)
            return {"D": [[self.encode(k, depth + 1), self.encode(v, depth + 1)]
                          for k, v in obj.items()], "n": n}
        return self._instance(obj, t, depth)  # functions, classes, modules: not allowed

    def _instance(self, obj, t: type, depth: int):
        ref = self._allowed(t)
        try:
            rv = obj.__reduce_ex__(4)
        except Exception as exc:
            raise NotCacheable(f"{ref}: {exc}") from exc
        if not isinstance(rv, tuple) or len(rv) < 2:
            raise NotCacheable(f"{ref} reduces to {type(rv).__name__}")
        rv = rv + (None,) * (5 - len(rv))
        func, args, state, list_items, dict_items = rv[:5]
        if list_items is not None or dict_items is not None:
            raise NotCacheable(f"{ref} is a container subclass")
        n = self._number(obj)
        if func is copyreg.__newobj__ and isinstance(args, tuple) and args[:1] == (t,):
            node = {"O": ref, "n": n}
            if len(args) > 1:  # arguments of __new__ (e.g. the fields of a NamedTuple)
                node["a"] = self.encode(tuple(args[1:]), depth + 1)
        elif func is t:  # the class called with arguments (e.g. a stateless work buffer)
            node = {"N": ref, "n": n, "a": self.encode(tuple(args), depth + 1)}
        else:
            raise NotCacheable(f"{ref} reduces through {func!r:.80}")
        if state is not None:
            node["s"] = self.encode(state, depth + 1)
        return node


def encode_state(obj, extra_class: type | None = None) -> tuple[object, list[np.ndarray]]:
    """The plain-data form of ``obj``: a JSON-compatible node tree and its arrays.

    Parameters
    ----------
    obj : object
        What to encode (see the module docstring for what an object graph may hold).
    extra_class : type, optional
        One class outside the package whose instances may be encoded too (a detector
        class that declares ``fit_state_cacheable = True``).

    Returns
    -------
    tree : JSON-compatible object
        Nodes: plain JSON scalars; ``{"F": "nan"}`` non-finite floats; ``{"C": [re, im]}``;
        ``{"S": i}`` numpy scalars and ``{"A": i, "n": k}`` arrays (``i``: index into
        ``arrays``); ``{"L"|"T"|"D": items, "n": k}`` lists, tuples, dicts (items as
        ``[key, value]`` pairs); ``{"O": "module:Class", "n": k, "s": state}``
        (``"a"``: arguments of ``__new__``, if any) and ``{"N": ..., "a": args}`` (the
        class called) instances; ``{"R": k}`` a second reference to node ``k`` (shared
        objects stay shared, cycles are kept).
    arrays : list of numpy.ndarray
        The arrays, in the order of their indices.

    Raises
    ------
    NotCacheable
        If the graph holds anything else.
    """
    enc = _Encoder(extra_class)
    return enc.encode(obj), enc.arrays


def _decodable_module(module: str) -> bool:
    """True for a module of :data:`_DECODABLE_LAYERS` (checked before anything is imported)."""
    if not _MODULE_RE.fullmatch(module):
        return False
    parts = module.split(".")
    return (len(parts) >= 3 and parts[0] == _PACKAGE_PREFIX.rstrip(".")
            and parts[1] in _DECODABLE_LAYERS and "__main__" not in parts)


class _Decoder:
    def __init__(self, arrays: list[np.ndarray], extra_class: type | None):
        self.arrays = arrays
        self.nodes: dict[int, object] = {}
        self.extra = extra_class
        self.extra_ref = None if extra_class is None else _class_ref(extra_class)

    def _class(self, ref) -> type:
        if not isinstance(ref, str) or ref.count(":") != 1:
            raise ValueError(f"bad class reference {ref!r:.80}")
        if self.extra is not None and ref == self.extra_ref:
            return self.extra
        module, qual = ref.split(":")
        if not _decodable_module(module):
            raise ValueError(f"class {ref!r:.120} is not one of the package's library layers "
                             f"({', '.join(_DECODABLE_LAYERS)})")
        cls = importlib.import_module(module)
        for part in qual.split("."):
            cls = getattr(cls, part)
        if not isinstance(cls, type) or _class_ref(cls) != ref:
            raise ValueError(f"{ref!r} does not name a class")
        return cls

    def _register(self, node: dict, obj):
        n = node.get("n")
        if not isinstance(n, int) or n in self.nodes:
            raise ValueError(f"bad node number {n!r}")
        self.nodes[n] = obj
        return obj

    def decode(self, node, depth: int = 0):
        if depth > 200:
            raise ValueError("entry nested more than 200 levels")
        if node is None or isinstance(node, (bool, int, float, str)):
            return node
        if not isinstance(node, dict):
            raise ValueError(f"bad node of type {type(node).__name__}")
        if "R" in node:
            return self.nodes[node["R"]]
        if "F" in node:
            if node["F"] not in ("nan", "inf", "-inf"):
                raise ValueError(f"bad float {node['F']!r:.20}")
            return float(node["F"])
        if "C" in node:
            re, im = node["C"]
            return complex(self.decode(re), self.decode(im))
        if "S" in node:
            arr = self.arrays[node["S"]]
            if arr.ndim != 0:
                raise ValueError("a numpy scalar must be a 0-d array")
            return arr[()]
        if "A" in node:
            return self._register(node, self.arrays[node["A"]])
        if "L" in node:
            out: list = self._register(node, [])
            out.extend(self.decode(v, depth + 1) for v in node["L"])
            return out
        if "T" in node:
            return self._register(node, tuple(self.decode(v, depth + 1) for v in node["T"]))
        if "D" in node:
            d: dict = self._register(node, {})
            for k, v in node["D"]:
                d[self.decode(k, depth + 1)] = self.decode(v, depth + 1)
            return d
        if "O" in node or "N" in node:
            return self._instance(node, depth)
        raise ValueError(f"unknown node {sorted(node)[:4]}")

    def _instance(self, node: dict, depth: int):
        if "O" in node:
            cls = self._class(node["O"])
            args = self.decode(node["a"], depth + 1) if "a" in node else ()
            if not isinstance(args, tuple):
                raise ValueError("arguments of __new__ must be a tuple")
            obj = self._register(node, cls.__new__(cls, *args))
        else:
            cls = self._class(node["N"])
            args = self.decode(node["a"], depth + 1) if "a" in node else ()
            if not isinstance(args, tuple):
                raise ValueError("constructor arguments must be a tuple")
            obj = self._register(node, cls(*args))
        if "s" in node:
            _set_state(obj, self.decode(node["s"], depth + 1))
        return obj


def _set_state(obj, state) -> None:
    """Apply a reduced state as unpickling does (``__setstate__``, else ``__dict__`` and
    slots)."""
    setstate = getattr(obj, "__setstate__", None)
    if setstate is not None:
        setstate(state)
        return
    slots = None
    if isinstance(state, tuple) and len(state) == 2:
        state, slots = state
    if state:
        if not isinstance(state, dict):
            raise ValueError(f"state of {type(obj).__name__} is not a dict")
        obj.__dict__.update(state)
    if slots:
        for k, v in slots.items():
            setattr(obj, k, v)


def decode_state(tree, arrays: list[np.ndarray], extra_class: type | None = None):
    """The object of :func:`encode_state`'s ``(tree, arrays)`` (ValueError if malformed)."""
    try:
        return _Decoder(arrays, extra_class).decode(tree)
    except (KeyError, IndexError, TypeError, AttributeError, ImportError) as exc:
        raise ValueError(f"malformed fit-cache entry: {type(exc).__name__}: {exc}") from exc


# -- arrays packed into one buffer ---------------------------------------------------------
def _pack(arrays: list[np.ndarray]) -> tuple[list[dict], bytes]:
    specs, chunks, offset = [], [], 0
    for a in arrays:
        order = "F" if a.flags.f_contiguous and not a.flags.c_contiguous else "C"
        raw = a.tobytes(order=order)
        specs.append({"dtype": a.dtype.str, "shape": list(a.shape), "order": order,
                      "offset": offset, "nbytes": len(raw),
                      "writeable": bool(a.flags.writeable)})
        chunks.append(raw)
        offset += len(raw)
    return specs, b"".join(chunks)


def _unpack(specs: list[dict], data: np.ndarray) -> list[np.ndarray]:
    out = []
    buf = data.tobytes() if not data.flags.c_contiguous else data
    for s in specs:
        dtype = np.dtype(s["dtype"])
        if dtype.kind not in _ARRAY_KINDS or dtype.fields is not None:
            raise ValueError(f"array dtype {dtype} not allowed")
        shape = tuple(int(v) for v in s["shape"])
        count = math.prod(shape)
        if count * dtype.itemsize != s["nbytes"]:
            raise ValueError("array size does not match its shape")
        flat = np.frombuffer(buf, dtype=dtype, count=count, offset=int(s["offset"]))
        a = flat.reshape(shape, order=s["order"]).copy(order=s["order"])  # own memory
        if not s["writeable"]:
            a.flags.writeable = False
        out.append(a)
    return out
