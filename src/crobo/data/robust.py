"""Surviving broken clips: skip, warn once, count, and stop past a share.

:func:`crobo.data.sources.build_source` wraps every source in :class:`RobustSource`.
"""

from __future__ import annotations

import warnings
from collections import Counter

import numpy as np

from crobo.data.clip_source import BadDataWarning, ClipSource
from crobo.data.video import BadClipError
from crobo.errors import ConfigError, DataError


def _share_lower_bound(bad: int, seen: int, z: float = 3.0) -> float:
    """Wilson lower bound of a broken share from ``bad`` of ``seen`` (z = 3: checked after
    every read, a false stop must stay rare)."""
    p, zz = bad / seen, z * z / seen
    return max(0.0, (p + zz / 2 - z * np.sqrt(p * (1 - p) / seen + zz / (4 * seen))) / (1 + zz))


class RobustSource:
    """A source that survives broken clips: skip, warn once, count, and fail past a share.

    ``read`` of a clip that raises :class:`BadClipError` marks it bad (never read again),
    warns once naming the file, and reads another clip drawn from the same ``rng``, so
    the replacement is as reproducible as the original draw. A ``DataError`` with the
    summary is raised when the bad share (clips found broken here plus those the inner
    source already left out as broken, missing files excluded) passes ``max_bad_fraction``,
    or at once when no clip is readable. Each data-loader worker counts its own reads, so
    once ``min_seen`` distinct clips were read the share is also estimated from those
    (a worker reads only its part of the data: waiting for the total would take epochs),
    by a lower confidence bound, so a share just under the limit does not stop a run.
    """

    def __init__(
        self,
        source: ClipSource,
        max_bad_fraction: float = 0.1,
        max_tries: int = 100,
        min_seen: int = 20,
    ) -> None:
        if not 0.0 <= max_bad_fraction <= 1.0:
            raise ConfigError(f"max_bad_fraction must be in [0, 1], got {max_bad_fraction}")
        self.source = source
        self.max_bad_fraction = max_bad_fraction
        self.max_tries = max_tries
        self.bad: dict[int, str] = {}  # clip index -> reason
        self.seen: set[int] = set()  # clip indices read (ok or not)
        self.min_seen = min_seen
        inner = getattr(source, "summary", dict)()
        self._known_bad = sum(
            n for reason, n in inner.items() if reason not in ("clips", "missing")
        )
        if self._known_bad and self._known_bad / (self._known_bad + len(source)) > max_bad_fraction:
            raise DataError(
                f"too much broken data in {getattr(source, 'where', 'the source')}: "
                f"{self._summary_line()}; fix or re-encode the files (crobo data prepare) "
                "or raise data.max_bad_fraction"
            )

    def __len__(self) -> int:
        return len(self.source)

    def describe(self, index: int) -> str:
        return self.source.describe(index)

    def read(
        self, index: int, rng: np.random.Generator, count: int, gap: tuple[int, int] | None
    ) -> list[tuple[np.ndarray, np.ndarray | None]]:
        for _ in range(self.max_tries):
            if index not in self.bad:
                self.seen.add(index)
                try:
                    return self.source.read(index, rng, count, gap)
                except BadClipError as err:
                    self._mark(index, err)
            index = int(rng.integers(len(self.source)))
        raise DataError(
            f"{self.max_tries} draws in a row hit broken clips ({self._summary_line()}); "
            "check the data or lower data.max_bad_fraction"
        )

    def _mark(self, index: int, err: BadClipError) -> None:
        self.bad[index] = err.reason
        warnings.warn(f"skipping a broken clip: {err}", BadDataWarning, stacklevel=3)
        total = len(self.source) + self._known_bad
        if len(self.bad) == len(self.source):
            raise DataError(
                f"no clip of {len(self.source)} is readable ({self._summary_line()}); "
                f"the last: {err}"
            )
        if (len(self.bad) + self._known_bad) / total > self.max_bad_fraction:
            raise DataError(
                f"too much broken data: {self._summary_line()}, more than "
                f"max_bad_fraction={self.max_bad_fraction}; the last: {err}"
            )
        if len(self.seen) >= self.min_seen:
            low = _share_lower_bound(len(self.bad), len(self.seen))
            estimate = (self._known_bad + len(self.source) * low) / total
            if estimate > self.max_bad_fraction:
                raise DataError(
                    f"too much broken data: {len(self.bad)} of the {len(self.seen)} clips read "
                    f"so far are broken (at least {estimate:.0%} of the data, more than "
                    f"max_bad_fraction={self.max_bad_fraction}; {self._summary_line()}); "
                    f"the last: {err}"
                )

    def summary(self) -> dict[str, int]:
        """Counts: ``clips`` (usable at the start), ``bad`` (found broken here), and by reason."""
        counts = Counter(getattr(self.source, "summary", dict)())
        counts.update(self.bad.values())
        counts["bad"] = len(self.bad)
        return dict(counts)

    def _summary_line(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.summary().items())
