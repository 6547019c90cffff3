"""One recorded agent on the 0.1 s grid."""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from roundabout_env.kinematics import DT, Kinematics, kinematics


@dataclass(frozen=True, eq=False)
class Track:
    """A recorded agent: frames on the 10 Hz grid, positions and CSV velocities in metres."""

    track_id: int
    agent_type: str
    frames: np.ndarray     # (T,) int frame ids, consecutive
    xy: np.ndarray         # (T, 2) recorded positions
    vxy: np.ndarray        # (T, 2) recorded velocities (a forward difference in the data)
    psi: np.ndarray        # (T,) recorded heading
    length: float
    width: float
    source: str = field(default="", compare=False)

    @property
    def t(self) -> np.ndarray:
        """Time in seconds, frame ids * 0.1 s."""
        return self.frames * DT

    @property
    def first_frame(self) -> int:
        return int(self.frames[0])

    @property
    def last_frame(self) -> int:
        return int(self.frames[-1])

    def __len__(self) -> int:
        return len(self.frames)

    @cached_property
    def kin(self) -> Kinematics:
        """Savitzky-Golay kinematics of the recorded positions (use these, not raw differences)."""
        return kinematics(self.xy)

    def slice_frames(self, start: int, stop: int) -> slice:
        """Index slice of frames in [start, stop)."""
        return slice(max(start - self.first_frame, 0), max(stop - self.first_frame, 0))

    def at_frames(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(positions (F, 2), valid (F,)) at the given frame ids; NaN where absent."""
        idx = np.asarray(frames) - self.first_frame
        valid = (idx >= 0) & (idx < len(self))
        out = np.full((len(idx), 2), np.nan)
        out[valid] = self.xy[idx[valid]]
        return out, valid
