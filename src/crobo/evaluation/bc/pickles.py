"""Reading the reference harnesses' demo pickles (R3M, CortexBench) without running their code.

A pickle can name any importable function and have it called while it loads, so `pickle.load`
on a downloaded file runs whatever the file asks for. The demo files of R3M and CortexBench only
hold lists and dicts of numpy arrays, strings and numbers; `load_pickle` admits exactly those
(the numpy functions that rebuild arrays and scalars) and refuses any other reference with a
message, before anything is called.
"""

from __future__ import annotations

import pickle
from pathlib import Path

from crobo.errors import DataError

# (module, name) pairs a pickle of numpy arrays refers to; numpy 2 moved numpy.core to _core.
ALLOWED: frozenset[tuple[str, str]] = frozenset(
    (module, name)
    for module in ("numpy.core.multiarray", "numpy._core.multiarray")
    for name in ("_reconstruct", "scalar")
) | {("numpy", "ndarray"), ("numpy", "dtype"), ("collections", "OrderedDict")}


class RefusedPickle(pickle.UnpicklingError):
    """A pickle referred to something other than numpy arrays and plain containers."""


class _DataOnly(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        if (module, name) not in ALLOWED:
            raise RefusedPickle(f"{module}.{name}")
        return super().find_class(module, name)


def load_pickle(path: Path, what: str) -> object:
    """The object in a demo pickle, admitting only numpy arrays, lists, dicts, strings and
    scalars. `what` names the file's kind in messages (e.g. "R3M demonstration pickle").

    Raises:
        DataError: the file is missing, unreadable, or refers to anything else (then nothing
            it names has been called).
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            return _DataOnly(f).load()
    except FileNotFoundError:
        raise DataError(f"{what} {path} is missing") from None
    except RefusedPickle as err:
        raise DataError(
            f"{what} {path} refers to {err}, which crobo does not load: demo pickles may hold "
            "only numpy arrays, lists, dicts, strings and numbers, and unpickling anything else "
            "can run code. Convert the file to plain arrays (or record the demos with `crobo "
            "demos`) and try again."
        ) from None
    except (OSError, pickle.UnpicklingError, EOFError, ValueError, TypeError) as err:
        raise DataError(f"cannot read {what} {path} ({err})") from err


def load_paths(path: Path, what: str, layout: str) -> list[dict]:
    """A pickle that must hold a list of path dicts (`layout` names whose, for the message)."""
    paths = load_pickle(path, what)
    if not isinstance(paths, list) or not all(isinstance(p, dict) for p in paths):
        raise DataError(
            f"{path} should hold a list of path dicts ({layout} layout), got {type(paths).__name__}"
        )
    return paths
