"""The contract every clip source keeps (see docs/DESIGN.md) and the warning for skipped data."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


class BadDataWarning(UserWarning):
    """A clip was skipped or files were missing; the message names them."""


@runtime_checkable
class ClipSource(Protocol):
    def __len__(self) -> int: ...

    def describe(self, index: int) -> str: ...

    def read(
        self, index: int, rng: np.random.Generator, count: int, gap: tuple[int, int] | None
    ) -> list[tuple[np.ndarray, np.ndarray | None]]: ...


class PathClips:
    """`__len__` and `describe` for a source whose clips are the files in `self.paths`."""

    paths: list[str]

    def __len__(self) -> int:
        return len(self.paths)

    def describe(self, index: int) -> str:
        return self.paths[index]
