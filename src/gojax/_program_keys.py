"""The key of a program in gojax's program cache (:func:`gojax._cache.run_program`): a SHA-256
of what determines the program (gojax's source, the JAX and jaxlib versions, the backend, the
XLA flags, the float64 setting, the structure and static settings of the model and solver, the
shapes and dtypes of its inputs).

The digest is worked out from the text of those parts (a few hundred microseconds for a model's
structure), once per distinct set of them in a process: later calls find it by the parts
themselves, compared as :func:`jax.jit` compares its static arguments (their pytree structures
and leaves by ``==`` and ``hash``, the leaves' types too), which is the same program.
``gj.solve`` looks up one or two programs per call: worked out each time, the two keys of a staged
model took about 1 of the 3.7 ms of host time in a call on subject01 (PPS, 151 frames).
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

import jax

from ._memo import IdentityMemo

__all__ = ["program_key"]


@functools.cache
def source_digest() -> str:
    """SHA-256 of gojax's own source files: a program traced from other code is never reused."""
    h = hashlib.sha256()
    root = Path(__file__).resolve().parent
    for f in sorted(root.rglob("*.py")):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


@functools.cache
def installation() -> str:
    """What a process cannot change once JAX runs: gojax's source, the JAX and jaxlib
    versions, the backend and its device (read once: the package metadata is files)."""
    from importlib.metadata import version

    return "\0".join(
        [source_digest(), jax.__version__, version("jaxlib"), jax.default_backend(), str(jax.devices()[0].device_kind)]
    )


def _digest(parts: tuple) -> str:
    """SHA-256 of the text of ``parts`` (:func:`program_key`) and of :func:`installation`."""
    name, flags, x64, static_def, static_leaves, treedef, avals = parts
    h = hashlib.sha256()
    text = [
        name,
        installation(),
        flags,
        str(x64),
        str(static_def),
        repr([x for _, x in static_leaves]),
        str(treedef),
        repr([(tuple(shape), str(dtype), bool(weak)) for shape, dtype, weak in avals]),
    ]
    for p in text:
        h.update(p.encode())
        h.update(b"\0")
    return h.hexdigest()


#: :func:`_digest` kept per distinct parts (far more than the programs one process asks for)
_known_digest = functools.lru_cache(maxsize=4096)(_digest)


def _static_parts(static) -> tuple:
    """``static``'s pytree structure and its leaves with their types (2 and 2.0 are equal, not
    the same program)."""
    static_leaves, static_def = jax.tree_util.tree_flatten(static)
    return static_def, tuple((type(x), x) for x in static_leaves)


#: :func:`_static_parts` kept per ``static`` object: flattening a model's structure (its joints'
#: primitives) is most of a key's cost, and :func:`gojax.solve` passes the same ``static`` object
#: on every call with one model and one set of settings (:mod:`gojax._memo`)
_known_static_parts = IdentityMemo(_static_parts, size=64)


def program_key(name: str, static, treedef, leaves) -> str:
    """The program cache's key of the program ``name`` of ``static`` (everything that is not an
    array) on inputs ``leaves`` (arrays or :class:`jax.ShapeDtypeStruct`) of pytree ``treedef``."""
    static_def, static_leaves = _known_static_parts(static)
    parts = (
        name,
        os.environ.get("XLA_FLAGS", ""),
        bool(jax.config.jax_enable_x64),
        static_def,
        static_leaves,
        treedef,
        tuple((x.shape, x.dtype, getattr(x, "weak_type", False)) for x in leaves),
    )
    try:
        return _known_digest(parts)
    except TypeError:  # an unhashable static leaf: the digest every time
        return _digest(parts)
