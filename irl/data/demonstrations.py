"""Demonstrations: non-interactive drives (NID) and interactive merging pairs (ID).

Types first; the selection rules (routing-graph based) follow below them; the NID rule's routes and free
drives are in :mod:`irl.data.nid`.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from roundabout_env.episode import Agents  # the agent arrays of every episode, below irl and the env
from roundabout_env.kinematics import DT, Kinematics, kinematics
from roundabout_env.reference import ReferencePath

from irl.data.nid import NIDRules, RouteChoice, nid_routes  # noqa: F401 (re-exported: the NID rule)


@dataclass(frozen=True, eq=False)
class Interaction:
    """The other vehicle of an ID pair and the conflict (merge) point they share."""

    other_id: int
    other_xy: np.ndarray           # (N, 2) recorded positions of the other vehicle
    other_length: float
    other_width: float
    conflict_xy: np.ndarray        # (2,) the merge point
    ego_s0: float                  # ego's arc length to the conflict point at the first frame, along its own path
    other_s: np.ndarray            # (N,) other's arc length to the conflict point (negative once past it)
    ego_first: bool                # the ego reached the conflict point before the other (it "passed")

    @cached_property
    def other_kin(self) -> Kinematics:
        return kinematics(self.other_xy)


@dataclass(frozen=True, eq=False)
class Demonstration:
    """One demonstration: the ego's recorded trajectory and everything a sampler or env needs around it."""

    key: str                      # "<scenario>/<file NNN>/<track id>[-<other id>]"
    kind: str                     # "NID", "ID", or "drive" (an ego's whole recorded drive, see whole_drives)
    scenario: str
    file_index: int
    track_id: int
    frames: np.ndarray            # (N,) frame ids on the 10 Hz grid
    xy: np.ndarray                # (N, 2) recorded ego positions
    length: float
    width: float
    route: tuple[str, str]        # (entry arm, exit arm) labels, e.g. ("W", "E")
    lanelets: tuple[int, ...]     # the route's lanelet sequence
    reference: ReferencePath      # the route's centreline
    v_des: float                  # the map's speed limit, m/s
    agents: Agents                # surrounding recorded agents during the horizon
    interaction: Interaction | None = None
    split: str = ""               # the paper's split: "train", "test" or "reserve"
    fold: str = ""                # within "train": "fit" or "val" (the validation split); "" elsewhere
    meta: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.frames)

    @property
    def duration(self) -> float:
        return (self.n - 1) * DT

    @cached_property
    def kin(self) -> Kinematics:
        """Smoothed ego kinematics (Savitzky-Golay; the only kinematics to use)."""
        return kinematics(self.xy)

    @property
    def initial_state(self) -> dict:
        """Position, heading, speed and longitudinal acceleration at the first frame (smoothed)."""
        k = self.kin
        return {"xy": k.xy[0].copy(), "heading": float(k.heading[0]), "speed": float(k.speed[0]),
                "a_lon": float(k.a_lon[0])}


# --------------------------------------------------------------------------- rules
@dataclass(frozen=True)
class IDRules:
    """Interactive pairs: an ego merging into the ring and a vehicle already in it."""

    merge_radius: float = 4.0       # m: both vehicles pass this close to the merge point
    max_distance: float = 20.0      # m: the interaction window has 0 < d <= this for both
    min_window: float = 2.0         # s
    max_arrival_gap: float = 2.0    # s: between the two arrivals at the merge point, at the reference speed limit
    # the gap scales by reference_speed / the map's speed limit, so that it is the same spacing (22.4 m at the
    # limit) on a slower roundabout; SR's and FT's limit is the reference (25 mph), so there it is 2 s
    reference_speed: float = 11.176  # m/s


@dataclass(frozen=True)
class SplitSizes:
    """Paper sizes; smaller sets are split in the same proportion, the remainder is a reserve.

    ``validation_fraction`` of the training split (seeded by ``seed`` too) is the validation split "val";
    the rest of it is "fit". Defaults, ablations and sensitivity studies fit on "fit" and score on "val";
    the final tables train on the paper's whole "train" split and score on "test".
    """

    train: int
    test: int
    seed: int = 0
    validation_fraction: float = 0.2

    def __post_init__(self):
        if not 0.0 <= self.validation_fraction < 1.0:
            raise ValueError(f"validation_fraction must be in [0, 1), got {self.validation_fraction}")


NID_SPLIT = SplitSizes(80, 33)
ID_SPLIT = SplitSizes(150, 83)
SPLITS = ("train", "fit", "val", "test", "reserve", "all")
AGENT_RADIUS = 60.0  # m: recorded agents that never come this close to the ego are left out


@dataclass(frozen=True, eq=False)
class DemonstrationSet:
    kind: str
    scenario: str
    demos: list[Demonstration]
    sizes: SplitSizes

    def split(self, name: str) -> list[Demonstration]:
        """The demonstrations of a split: "train" (the paper's whole training split), "fit" and "val" (its
        seeded validation carve-out and the rest, see :class:`SplitSizes`), "test", "reserve" or "all"."""
        if name == "all":
            return list(self.demos)
        if name in ("fit", "val"):
            return [d for d in self.demos if d.fold == name]
        if name not in SPLITS:
            raise ValueError(f"unknown split {name!r}: expected {', '.join(SPLITS)}")
        return [d for d in self.demos if d.split == name]

    def __len__(self) -> int:
        return len(self.demos)

    def resplit(self, seed: int) -> "DemonstrationSet":
        """The set under split ``seed``: 0 is its own split (the paper's); k > 0 a seeded random split of its
        train and test demonstrations at the same sizes (the paper's split is a plain permutation, so this one
        is not stratified either), with its own validation fold; the reserve stays out. Relabelled copies:
        this set's demonstrations keep their labels."""
        if seed == 0:
            return self
        if seed < 0:
            raise ValueError(f"a split seed must be >= 0, got {seed}")
        pool = [replace(d) for d in self.demos if d.split in ("train", "test")]
        n_train = sum(d.split == "train" for d in pool)
        sizes = replace(self.sizes, train=n_train, test=len(pool) - n_train, seed=int(seed))
        return DemonstrationSet(self.kind, self.scenario, assign_splits(pool, sizes), sizes)


def extract_nid(scenario, rules: NIDRules = NIDRules()) -> list[Demonstration]:
    """NID demonstrations of a loaded :class:`~roundabout_env.scenario.Scenario`."""
    m = scenario.map
    _, drives = nid_routes(scenario, rules)
    refs = {lanes: m.reference_path(lanes) for lanes in {d[4] for d in drives}}
    return [_demo("NID", scenario, rec, track, track.frames[span], route, lanes, refs[lanes])
            for rec, track, route, span, lanes in drives]


def extract_id(scenario, rules: IDRules = IDRules()) -> list[Demonstration]:
    """ID pairs of a loaded scenario (rules in :class:`IDRules`): an ego entering the ring from a merge's entry
    lanelet and a vehicle on any ring lane flowing through the merge's conflict point on its lane."""
    m = scenario.map
    ring = m.ring_lanelets
    max_gap = rules.max_arrival_gap * rules.reference_speed / m.speed_limit
    out = []
    for rec in scenario.files:
        for merge in m.merges:
            p = np.array(merge.xy)
            egos = [(t, mt) for t, mt in zip(rec.tracks, rec.matches)
                    if _steps(mt.sequence, merge.entry_lanelet, merge.ring_lanelet)
                    and np.hypot(*(t.kin.xy - p).T).min() <= rules.merge_radius]
            others = [(t, mt, np.array(q)) for lane, q in (merge.conflicts or ((merge.ring_lanelet, merge.xy),))
                      for t, mt in zip(rec.tracks, rec.matches)
                      if _enters(mt.sequence, lane, ring)
                      and np.hypot(*(t.kin.xy - np.array(q)).T).min() <= rules.merge_radius]
            for ego, em in egos:
                d_e, arr_e = _distance_left(ego, p)
                for oth, om, q in others:
                    if oth.track_id == ego.track_id:
                        continue
                    lo, hi = max(ego.first_frame, oth.first_frame), min(ego.last_frame, oth.last_frame) + 1
                    if hi - lo < 2:
                        continue
                    d_o, arr_o = _distance_left(oth, q)
                    if abs(arr_e - arr_o) * DT > max_gap:
                        continue
                    frames = np.arange(lo, hi)
                    de, do = d_e[frames - ego.first_frame], d_o[frames - oth.first_frame]
                    inside = (de > 0) & (de <= rules.max_distance) & (do > 0) & (do <= rules.max_distance)
                    win = frames[inside]
                    if len(win) < 2 or (len(win) - 1) * DT < rules.min_window - 1e-9:
                        continue
                    win = np.arange(win[0], win[-1] + 1)
                    if not np.isin(om.lanelet[win - oth.first_frame], list(ring)).all():
                        continue
                    lanelets = m.routes.get(em.route) if em.route else None
                    lanelets = lanelets or em.sequence
                    inter = Interaction(
                        other_id=oth.track_id, other_xy=oth.xy[win - oth.first_frame],
                        other_length=oth.length, other_width=oth.width, conflict_xy=q,
                        ego_s0=float(d_e[win[0] - ego.first_frame]),
                        other_s=d_o[win - oth.first_frame], ego_first=bool(arr_e < arr_o))
                    out.append(_demo("ID", scenario, rec, ego, win, em.route or (em.entry, em.exit),
                                     tuple(lanelets), m.reference_path(lanelets), inter,
                                     meta={"merge": merge.arm}))
    return out


BACKING_UP = 0.2   # m driven against the recorded heading in one go: the vehicle backs up (not jitter)


def _forward_stretch(track, lo: int, hi: int, window_end: int) -> tuple[int, int]:
    """The frames ``lo..hi`` of a drive cut to where the vehicle drives forwards: after the last time it backs
    up before ``window_end`` and before the first time after it. The env's vehicles have no reverse gear (a few
    recorded drivers back up at an entry), so a drive that reverses cannot be replayed."""
    step = np.diff(track.xy[lo:hi + 1], axis=0)
    along = step[:, 0] * np.cos(track.psi[lo:hi]) + step[:, 1] * np.sin(track.psi[lo:hi])
    back = np.r_[False, along < 0, False]
    starts, ends = np.flatnonzero(~back[:-1] & back[1:]), np.flatnonzero(back[:-1] & ~back[1:])  # runs [a, b)
    first, last = lo, hi
    for a, b in zip(lo + starts, lo + ends):   # frames a .. b-1 step backwards
        if -along[a - lo:b - lo].sum() < BACKING_UP:
            continue
        if a >= window_end:
            last = a
            break
        first = b
    return first, last


def whole_drives(scenario, demos: list[Demonstration]) -> list[Demonstration]:
    """The whole recorded drives of the egos of ``demos`` (kind "drive"): each ego's track from the first to the
    last frame its centre is on its route's road (within the reference's bounds, between its ends: recordings
    start and end off it, beyond the arms' lanelets), on the demonstration's route, with its surrounding
    agents, and never shorter than the demonstration's window (except where the ego backs up, which a drive
    starts after: :func:`_forward_stretch`); one per ego (an ID ego of several
    pairs drives once), keyed "<scenario>/<file NNN>/<track id>", in the split and fold of its first
    demonstration. For closed-loop evaluation: an ID window is about 3 s around a merge, a drive its whole
    way through the roundabout."""
    files = {rec.file.index: rec for rec in scenario.files}
    out, seen = [], set()
    for d in demos:
        if (d.file_index, d.track_id) in seen:
            continue
        seen.add((d.file_index, d.track_id))
        rec = files[d.file_index]
        track = rec.track(d.track_id)
        on = np.flatnonzero(_on_route(d.reference, track.xy))
        lo, hi = min(on[0], d.frames[0] - track.first_frame), max(on[-1], d.frames[-1] - track.first_frame)
        lo, hi = _forward_stretch(track, lo, hi, d.frames[-1] - track.first_frame)
        drive = _demo("drive", scenario, rec, track, track.frames[lo:hi + 1], d.route, d.lanelets, d.reference,
                      meta={"of": d.key})
        object.__setattr__(drive, "split", d.split)
        object.__setattr__(drive, "fold", d.fold)
        out.append(drive)
    return out


def load_demonstrations(root, scenario: str, kind: str = "NID", sizes: SplitSizes | None = None,
                        rules: NIDRules | IDRules | None = None, files: list[int] | None = None,
                        progress: bool = True) -> DemonstrationSet:
    """Load a scenario, extract its NID or ID demonstrations and assign the seeded split."""
    from roundabout_env.scenario import Scenario, load_scenario
    sc = root if isinstance(root, Scenario) else load_scenario(root, scenario, files=files, progress=progress)
    if kind == "NID":
        demos = extract_nid(sc, rules or NIDRules())
    elif kind == "ID":
        demos = extract_id(sc, rules or IDRules())
    else:
        raise ValueError(f"unknown demonstration kind {kind!r}: expected 'NID' or 'ID'")
    sizes = sizes or (NID_SPLIT if kind == "NID" else ID_SPLIT)
    return DemonstrationSet(kind, sc.name, assign_splits(demos, sizes), sizes)


def assign_splits(demos: list[Demonstration], sizes: SplitSizes) -> list[Demonstration]:
    """A seeded permutation of the set sorted by (file, track id): train, test, then reserve; then a
    second seeded permutation of the training split marks its validation fold."""
    demos = sorted(demos, key=lambda d: (d.file_index, d.track_id, d.meta.get("other", -1)))
    n = len(demos)
    n_train, n_test = sizes.train, sizes.test
    if n < n_train + n_test:
        n_train = int(round(n * sizes.train / (sizes.train + sizes.test)))
        n_test = n - n_train
    perm = np.random.default_rng(sizes.seed).permutation(n)
    label = np.empty(n, dtype=object)
    label[perm[:n_train]] = "train"
    label[perm[n_train:n_train + n_test]] = "test"
    label[perm[n_train + n_test:]] = "reserve"
    train = perm[:n_train]
    n_val = int(round(sizes.validation_fraction * n_train))
    fold = np.full(n, "", dtype=object)
    fold[train] = "fit"
    fold[np.random.default_rng([sizes.seed, 1]).permutation(train)[:n_val]] = "val"
    for d, lab, f in zip(demos, label, fold):
        object.__setattr__(d, "split", str(lab))
        object.__setattr__(d, "fold", str(f))
    return demos


# --------------------------------------------------------------------------- helpers
def _on_route(reference: ReferencePath, xy: np.ndarray) -> np.ndarray:
    """Per position: on the route's road (between its ends, within its left and right bounds)."""
    s, d = reference.project(xy)
    left, right = reference.width_at(s)
    return (s > 0) & (s < reference.length) & (d <= left) & (d >= -right)


def _enters(sequence: tuple[int, ...], lanelet: int, ring) -> bool:
    """The sequence steps into ``lanelet`` from a ring lanelet (circulating, not entering)."""
    return any(y == lanelet and x in ring for x, y in zip(sequence, sequence[1:]))


def _steps(sequence: tuple[int, ...], a: int, b: int) -> bool:
    return any(x == a and y == b for x, y in zip(sequence, sequence[1:]))


def _distance_left(track, point: np.ndarray) -> tuple[np.ndarray, int]:
    """Arc length left to a point along the track's own path (per frame), and the frame of arrival."""
    xy = track.kin.xy
    s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(xy, axis=0).T))]
    k = int(np.hypot(*(xy - point).T).argmin())
    return s[k] - s, track.first_frame + k


def _demo(kind, scenario, rec, track, frames, route, lanelets, reference, interaction=None, meta=None):
    sl = slice(int(frames[0]) - track.first_frame, int(frames[-1]) - track.first_frame + 1)
    xy = track.xy[sl]
    key = f"{scenario.name}/{rec.file.index:03d}/{track.track_id}"
    meta = dict(meta or {})
    if interaction is not None:
        key += f"-{interaction.other_id}"
        meta["other"] = interaction.other_id
    return Demonstration(
        key=key, kind=kind, scenario=scenario.name, file_index=rec.file.index, track_id=track.track_id,
        frames=np.asarray(frames), xy=xy, length=track.length, width=track.width,
        route=tuple(route), lanelets=tuple(lanelets), reference=reference, v_des=scenario.map.speed_limit,
        agents=_agents(rec, track.track_id, np.asarray(frames), xy), interaction=interaction, meta=meta)


def _agents(rec, ego_id: int, frames: np.ndarray, ego_xy: np.ndarray) -> Agents:
    lo, hi = int(frames[0]), int(frames[-1])
    rows = []
    for t in rec.tracks:
        if t.track_id == ego_id or t.last_frame < lo or t.first_frame > hi:
            continue
        xy, valid = t.at_frames(frames)
        dist = np.hypot(*(xy[valid] - ego_xy[valid]).T)
        if dist.min() > AGENT_RADIUS:
            continue
        idx = np.clip(frames - t.first_frame, 0, len(t) - 1)
        rows.append((t.track_id, xy, np.where(valid, t.kin.heading[idx], np.nan),
                     np.where(valid, t.kin.speed[idx], np.nan), t.length, t.width, valid))
    n = len(frames)
    if not rows:
        return Agents.empty(n)
    ids, xy, hd, sp, ln, wd, va = zip(*rows)
    return Agents(np.array(ids), np.stack(xy), np.stack(hd), np.stack(sp), np.array(ln), np.array(wd),
                  np.stack(va))
