"""The sampler's parameters: one typed, frozen config whose defaults are the paper's (where it gives them).

The paper fixes only the elastic-band force weights (1/3 each) and F_threshold = 1.0; the rest are
physically plausible values for passenger cars in a roundabout, chosen so that the sample set
covers what the recorded drivers do (several speed caps and lateral-acceleration limits model
driver styles, see ``SpeedConfig``).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from functools import cached_property

from roundabout_env.cache import key_of
from roundabout_env.configs import merge_config


@dataclass(frozen=True)
class PathConfig:
    """Step I: paths by a discrete elastic band over knots along the reference path."""

    knot_spacing: float = 6.0          # m between elastic-band stations (linear interpolation between)
    lateral_step: float = 0.2          # m between lateral nodes across the lane
    max_lateral_change: float = 2.0    # m, bound on |d_(i+1) - d_i| between stations (Frenet offsets of a straight
                                       # line change fast where the reference bends: the contraction limits zigzags)
    w_contract: float = 1.0 / 3.0      # paper
    w_repel: float = 1.0 / 3.0         # paper
    w_attract: float = 1.0 / 3.0       # paper
    f_threshold: float = 1.0           # paper: nodes with a weighted force above it are not used
    # Normalisers: each force term is 1 at its scale, so that with weights 1/3 a node passes when
    # the three normalised terms sum to at most 3 (e.g. at the lane edge, straight, far from obstacles).
    contract_scale: float = 3.0        # m of |2 p_i - p_(i-1) - p_(i+1)| (the 16 m ring centre line at 6 m spacing: 2.25 m)
    repel_distance: float = 0.5        # m of clearance at which the repulsion term is 1 (it is distance/clearance)
    boundary_margin: float = 0.1       # m kept between the vehicle's side and the road bound
    target_spread: float = 2.0         # m: those offsets span +-this around the centre (clipped to the room)
    n_offset_paths: int = 5            # paths steering to constant offsets spread across the lane
    # Paths towards the least-curvature line, scaled by these fractions: drivers cut the ring a little (0.25),
    # and the full racing line (1.0) adds the fastest, smoothest path. Chosen by 5-fold cross-validation over
    # the training split (SR NID 80, FT ID 150 held-out demonstrations, paper protocol; the test split was not
    # read): benchmarks/bench_ablations.py --kinds NID,ID --cv 5 --known-reward 10 --rows "one 0.25 racing line
    # (previous default),full racing lines,racing lines 0.25/0.5/1,racing lines 0.5/1,racing lines 0.25/0.5".
    # Held-out MED NID / ID (m; paired ΔMED to (0.25,)) and known-reward NID cosine min over 10 seeds:
    #   (0.25,)            0.243 ± 0.012 / 0.083 ± 0.006                                      0.986
    #   (0.25, 1.0)        0.228 ± 0.012 / 0.078 ± 0.005 (-0.014 ± 0.011 / -0.005 ± 0.002)    0.986 (chosen)
    #   (0.25, 0.5, 1.0)   0.235 / 0.080;  (0.5, 1.0) 0.234 / 0.081;  (0.25, 0.5) 0.224 / 0.082   0.890, 0.922, 0.890
    # The synthetic single-lane sets are the same with or without the full line (its recovery cannot tell them
    # apart), and the humans' NID log-likelihood per held-out demonstration falls from -1.55 to -3.10 (ID -5.43,
    # -5.47): the full line is faster and smoother than the drivers, yet its sets' argmax is closer to them.
    racing_fractions: tuple[float, ...] = (0.25, 1.0)
    n_random_paths: int = 3            # paths of the randomised search: random target offsets ...
    random_target_every: int = 4       # ... drawn every this many stations (linear in between)
    approach_length: float = 20.0      # m over which targets leave the start offset (exponentially)
    static_displacement: float = 1.0   # m: agents that move less than this over the horizon ...
    static_min_offset: float = 0.5     # m: ... and stand this far off the centre line are path obstacles
                                       # (a stopped car on the centre line is queueing: the ego follows it)
    # Moving agents' swept volume over this prediction horizon also repels and blocks path nodes.
    # Off by default: sampling covers the whole horizon at once, so the swept volume of ring traffic
    # would block the ego's own lane; moving agents are handled exactly by the space-time check.
    sweep_horizon: float = 0.0         # s


@dataclass(frozen=True)
class SmoothingConfig:
    """Step II: pure pursuit with a kinematic bicycle along each piecewise-linear path."""

    wheelbase: float = 2.7             # m
    lookahead_min: float = 5.0         # m (shorter look-aheads copy the 6 m kinks of the band: ring curvature 3x the drivers')
    lookahead_gain: float = 0.6        # s: look-ahead = min + gain * nominal speed
    tight_lookahead_min: float = 1.5   # m: paths that the long look-ahead swings into a static obstacle
    tight_lookahead_gain: float = 0.1  # s   are tracked again with this tighter one
    max_steer: float = 0.6             # rad
    step: float = 1.0                  # m, integration step (= the smoothed path's arc-length grid)
    nominal_a_lat: float = 2.0         # m/s^2, for the nominal speed that sets the look-ahead


@dataclass(frozen=True)
class SpeedConfig:
    """Step III: suggested time-optimal profiles and local piecewise-cubic samples around them."""

    # Hard limits every sample satisfies (feasibility).
    a_acc_max: float = 3.0             # m/s^2
    a_dec_max: float = 5.0             # m/s^2
    a_lat_max: float = 4.0             # m/s^2
    speed_limit_factor: float = 1.1    # hard speed limit = factor * demo.v_des (humans drive a little over)
    # Families of suggested profiles: one per (cap, lateral limit, acceleration) combination.
    cap_fractions: tuple[float, ...] = (0.45, 0.55, 0.65, 0.75, 0.85, 0.95, 1.05)   # caps as fractions of v_des
    initial_speed_caps: tuple[float, ...] = (-1.0, 0.0, 1.0)   # m/s: also caps at v0 + these (drivers who
                                                               # hold their speed; v0 may exceed the limit)
    initial_speed_margin: float = 1.0  # m/s: the hard speed limit is at least v0 + this
    a_lat_styles: tuple[float, ...] = (1.0, 1.8, 3.0)                # m/s^2, lateral-acceleration limits
    a_acc_styles: tuple[float, ...] = (0.8, 1.6)                     # m/s^2, accelerations of the suggestion
    a_brake: float = 1.5               # m/s^2, braking used by the suggestion before curves / stop lines
    # Local samples: C1 Hermite speed segments with knots every knot_interval seconds.
    knot_interval: float = 2.5         # s
    n_local: int = 3                   # local samples per suggestion (the first is unperturbed)
    dv_knot: float = 1.5               # m/s, half range of the knot speed perturbation
    dv_shift: float = 1.0              # m/s, half range of a shift common to all knots of a sample (after t=0):
                                       # a driver a little faster or slower all along
    # m/s^2, half range of the knot acceleration perturbation: wide enough that j_lon varies apart from a_lon
    # across a set (at 0.4, known-reward recovery on synthetic NID under the paper protocol fell to cosine 0.91
    # on one of 10 seeds; at 0.8 0.97: benchmarks/bench_known_reward.py, under the goal defaults before the
    # current ones, station +-2.5 m and the final speed free)
    da_knot: float = 0.8
    # Each sample's perturbations are scaled by one of these: humans change speed gently, so a share of
    # the samples must be as smooth as they are (SMIRL needs samples on both sides of a demonstration).
    perturbation_scales: tuple[float, ...] = (0.25, 1.0)
    # Suggestions are also offered smoothed in time (Gaussian, sigma in s; 0 = as planned): the time-optimal
    # plan switches between full acceleration, cruise and braking, far more abruptly than drivers do.
    suggestion_smoothing: tuple[float, ...] = (0.0, 1.5)
    negative_speed_tol: float = 0.05   # m/s: dips below -tol are rejected, smaller ones clipped to 0
    # Car following: keep a gap behind agents ahead in the path corridor.
    follow_gap: float = 2.0            # m bumper to bumper at standstill
    follow_decel: float = 2.0          # m/s^2 assumed for the safe-following speed


@dataclass(frozen=True)
class InteractionConfig:
    """Yield / pass decisions for interactive (ID) demonstrations."""

    zone_margin: float = 1.0           # m added to each vehicle's half length around the conflict point
    yield_gap: float = 0.3             # s after the other vehicle has left the zone
    pass_gap: float = 0.3              # s before the other vehicle arrives
    stop_decels: tuple[float, ...] = (0.7, 1.2, 2.0)  # m/s^2, decelerations of the yield suggestions


@dataclass(frozen=True)
class CollisionConfig:
    """Disk covers of the vehicles' rectangles."""

    n_disks: int = 3                   # disks along each vehicle's length
    margin: float = 0.0                # m extra clearance
    corridor: float = 4.0              # m: agents farther than this beyond the road room are skipped


GOALS = ("station", "free")
GOAL_BANDS = ("uniform", "edges")
PROTOCOL_LABELS = {"station": "paper protocol: goal-conditioned sample sets",
                   "free": "free-end protocol: forecasting"}
# Bumped whenever the sampler's code changes what it generates for the same parameters: it is part of the
# config hash, hence of the sample cache key, so that no cache serves samples of an older sampler.
ALGORITHM_VERSION = 3


@dataclass(frozen=True)
class SamplerConfig:
    """All sampler parameters.

    ``goal`` is the protocol. "station" is the paper's: eq. (4) defines a demonstration's sample set as the
    trajectories sharing its initial *and goal* conditions, and the paper's goal is the state the driver got
    to over the horizon: its final station (arc length) along the route, within ``goal_tolerance`` (ID pairs:
    ``interaction_goal_tolerance``), and its final speed, within ``goal_speed_tolerance`` (``None`` frees it;
    the defaults' figures are there). The
    lateral offset stays free, and so does the speed profile (they are what the reward explains:
    the path's shape and how the driver gets to the goal). Profiles are generated towards the goal
    (closed-form speed shapes per sample, :func:`irl.sampler.speed.steer_to_goal_state`), not filtered.
    "free" leaves the end free (the forecasting question: where will the car be after the horizon?).
    """

    goal: str = "station"
    # Defaults of the three goal fields below chosen together by 5-fold cross-validation over the training
    # split (SR NID 80, FT ID 150 demonstrations; benchmarks/bench_ablations.py --cv 5 --known-reward 10; the
    # test split was not read), under the constraint that known-reward recovery on synthetic NID keep cosine
    # >= 0.95 on each of 10 seeds. Held-out MED, NID / ID (m, ± se over demonstrations; known-reward NID min;
    # measured with one 0.25 racing line, the default then: with (0.25, 1.0) the chosen goal gives 0.228 / 0.078):
    #   station +-2.5 m uniform, end speed free (the previous defaults)  0.284 ± 0.014 / 0.110 ± 0.007  (0.963)
    #   station +-1 m uniform                                           0.260 / 0.087                    (0.893)
    #   station +-2.5 m, end speed +-0.5 m/s uniform                     0.230 / 0.099                    (0.942)
    #   station +-1 m, end speed +-0.5 m/s, edges                        0.231 / 0.084                    (0.941)
    #   station +-1 m, end speed +-1 m/s, edges (chosen)                 0.243 ± 0.012 / 0.083 ± 0.006    (0.986)
    #   station +-2.5 m, end speed +-0.5 m/s, edges                      0.248 / 0.087                    (0.978)
    # Both kinds favour the same goal, so one default serves both (paired ΔMED to the previous defaults
    # -0.041 ± 0.012 m NID, -0.026 ± 0.005 m ID).
    # m, half width of the band around the final station the samples end in (about a quarter car length
    # each way)
    goal_tolerance: float = 1.0
    # m: the station band of interactive (ID) demonstrations when it differs from ``goal_tolerance`` (None: the
    # same). On FT ID the learned cost prefers the band's near edge: under +-1 m edges the argmax ends about 1 m
    # short of the goal in 79 % of the held-out demonstrations (the sample closest to the human ends on it), 65 %
    # of its ADE is along the path rather than across it, and no theta >= 0 picks better (the direction chosen
    # for MED on the fit folds scores 0.079 held out). Chosen by 5-fold CV over the training split (FT ID 150;
    # the test split was not read) under a rule fixed before measuring: paired ΔMED below -2 standard errors and
    # a known-reward ID cosine minimum over 10 seeds not below the default's 0.839, NID unchanged.
    # benchmarks/bench_ablations.py --kinds ID --cv 5 --known-reward 10; ID held-out MED (m, ± se; paired ΔMED
    # to +-1 m) and known-reward ID cosine min / mean:
    #   +-1 m edges (the previous default)   0.078 ± 0.005                     0.839 / 0.952
    #   +-0.75 m edges                       0.069 ± 0.006 (-0.009 ± 0.002)    0.452 / 0.878
    #   +-0.5 m edges (chosen)               0.062 ± 0.006 (-0.016 ± 0.003)    0.875 / 0.959
    #   +-0.5 m uniform                      0.063 ± 0.006 (-0.015 ± 0.003)    0.560 / 0.910
    #   +-0.5 m edges, end speed +-0.5 m/s   0.062 ± 0.006 (-0.016 ± 0.003)    0.796 / 0.948
    #   +-0.25 m edges                       0.057 ± 0.007 (-0.021 ± 0.003)    0.557 / 0.894
    # NID keeps +-1 m: a shared +-0.5 m band leaves its held-out MED at 0.228 and drops its known-reward minimum
    # to 0.927 (< 0.95). Re-distribution grids (2, 4 bins, subsets), set sizes 250 / 1000, l1 0 / 0.01 / 0.1,
    # knot accelerations 1.2 / 1.6 and wider stop decelerations all stay within 0.077-0.089 on the old band.
    interaction_goal_tolerance: float | None = 0.5
    # How the perturbed samples' goal offsets (station and, if fixed, final speed) are drawn from their bands:
    # "uniform" over them, or "edges", at +- the tolerance (the unperturbed sample of each suggestion still ends
    # on the goal). With the distance pinned, the mean speed, hence v_des, varies across a set only through the
    # spread of the end stations and the path lengths: the Fisher information of synthetic NID's known reward
    # (Boltzmann-weighted within-set covariance) is smallest along v_des, and its predicted angle error, 0.201
    # rad at a uniform 1 m band (0.174 at 2.5 m), falls to 0.188 at 1 m edges, as at a uniform 2 m band (0.185),
    # with no sample outside the 1 m band. Wider da_knot (1.2, 1.6), dv_knot 2, knot intervals 2 / 3.5 s,
    # n_local 6 or three perturbation scales do not lower it (0.200-0.221)
    goal_band: str = "edges"
    # m/s: with a value, the goal also fixes the final speed (the demonstration's, within +- this), a second
    # closed-form condition per sample (:func:`irl.sampler.speed.steer_to_goal_state`); None leaves it free
    goal_speed_tolerance: float | None = 1.0
    paths: PathConfig = field(default_factory=PathConfig)
    smoothing: SmoothingConfig = field(default_factory=SmoothingConfig)
    speed: SpeedConfig = field(default_factory=SpeedConfig)
    interaction: InteractionConfig = field(default_factory=InteractionConfig)
    collision: CollisionConfig = field(default_factory=CollisionConfig)

    def __post_init__(self):
        if self.goal not in GOALS:
            raise ValueError(f"sampler goal must be one of {', '.join(GOALS)}, got {self.goal!r}")
        if self.goal_band not in GOAL_BANDS:
            raise ValueError(f"sampler goal_band must be one of {', '.join(GOAL_BANDS)}, got {self.goal_band!r}")
        if not self.goal_tolerance > 0:
            raise ValueError(f"goal_tolerance must be positive (m), got {self.goal_tolerance!r}")
        if self.interaction_goal_tolerance is not None and not self.interaction_goal_tolerance > 0:
            raise ValueError(f"interaction_goal_tolerance must be None or positive (m), got "
                             f"{self.interaction_goal_tolerance!r}")
        if self.goal_speed_tolerance is not None and not self.goal_speed_tolerance >= 0:
            raise ValueError(f"goal_speed_tolerance must be None or >= 0 (m/s), got {self.goal_speed_tolerance!r}")

    def goal_tolerance_of(self, interactive: bool) -> float:
        """m, the half width of the station band of a demonstration (interactive: an ID pair's)."""
        if interactive and self.interaction_goal_tolerance is not None:
            return self.interaction_goal_tolerance
        return self.goal_tolerance

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "SamplerConfig":
        """Defaults updated recursively by ``d`` (unknown keys raise)."""
        return merge_config(cls(), d, "sampler")

    def replace(self, **overrides) -> "SamplerConfig":
        """A copy with nested overrides, e.g. ``cfg.replace(speed={"n_local": 4})``."""
        return merge_config(self, overrides, "sampler")

    @cached_property   # (computed once per config: every cache path and every set asks for it)
    def hash(self) -> str:
        """A short stable digest of every parameter (part of the sample cache key)."""
        return key_of({"algorithm": ALGORITHM_VERSION, **asdict(self)})
