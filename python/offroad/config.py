"""Every tunable of the stack, with its default and unit, in one place: the grid
(`GridConfig`), the segmentation module and the tracker's memory (`PerceptionConfig`), the
closed loop (`NavConfig`: rates, speeds, mapping, planning, tracking, faults), and the path
follower (`ControlConfig`: Stanley, the speed PID and the speed profile). The library's
components take these values as arguments; the entry points (`offroad.stack.NavStack`,
`offroad.navigation.Navigator`, `offroad.perception.segment_frame`) take these objects and
default to them."""

from __future__ import annotations

from dataclasses import dataclass

from offroad.planner import OccupancyGrid


@dataclass(frozen=True)
class GridConfig:
    """The occupancy grid (the paper's 600 x 600 map)."""

    width: int = 600  # cells
    height: int = 600  # cells
    cell_size: float = 0.2  # metres per cell: 600 cells cover 120 m
    update: str = "latest"  # fusion rule: "latest" (the frame wins) or "log_odds"
    p_hit: float = 0.7  # log_odds: P(occupied) a frame's obstacle verdict stands for
    p_miss: float = 0.4  # log_odds: P(occupied) a frame's free verdict stands for

    def new_grid(self, origin: tuple[float, float] = (0.0, 0.0)) -> OccupancyGrid:
        """An empty (all UNKNOWN) grid of this shape, its cell (0, 0) corner at `origin`."""
        return OccupancyGrid(
            self.width,
            self.height,
            self.cell_size,
            origin,
            update=self.update,
            p_hit=self.p_hit,
            p_miss=self.p_miss,
        )


# The labelling server (`offroad label`): seconds a connection may stay silent (headers or body
# unsent) before it is closed, and connections served at once (more are answered 503).
LABEL_TIMEOUT = 10.0
LABEL_MAX_CONNECTIONS = 32

# The longest side `offroad segment` works at, in pixels: a larger photo is first downscaled
# (`perception.pipeline.fit_within`), so that a 10000 x 10000 photo costs the segmenter what a
# 2048 x 2048 one does.
SEGMENT_MAX_SIDE = 2048


@dataclass(frozen=True)
class PerceptionConfig:
    """The segmentation module (the paper's defaults)."""

    prompts_per_side: int = 8  # an 8 x 8 grid: 64 point prompts
    prompt_lo: tuple[float, float] = (0.05, 0.05)  # grid's first column / row, fractions of W / H
    prompt_hi: tuple[float, float] = (0.95, 0.95)  # grid's last column / row
    tau_iou: float = 0.5  # masks merge while their IoU is at least this
    tau_area: float = 10_000  # pixels on a 1280 x 720 frame, scaled with the image's area
    first_id: int = 1  # the number drawn on the first mask
    tracker_reset: int = 20  # frames between clearings of the tracker's memory
    # The coarse level (`offroad.perception.coarse`): unions of adjacent masks that belong
    # together, numbered after the fine masks, so that one number can name a whole region.
    coarse: bool = True  # False: the fine masks only, exactly as without the coarse level
    max_masks: int = 25  # numbered masks a frame, fine and coarse together: caps the coarse ones
    coarse_max: int = 12  # coarse masks a frame, at most (fewer where the fine ones leave less)
    coarse_width: int = 160  # pixels: the copy the coarse level measures colour and texture on
    coarse_lightness: float = 0.7  # weight of Lab's L against its colour axes there
    coarse_flatness: float = 100.0  # weight of the point cloud's flatness (0..1) where given


@dataclass(frozen=True)
class NavConfig:
    """The closed loop (`offroad.stack`, `offroad.navigation`): rates, speeds, when a run ends,
    mapping, the geometric check, planning, tracking, faults."""

    dt: float = 0.05  # seconds per control step (20 Hz)
    perception_every: int = 4  # control steps per perception, mapping and planning tick (5 Hz)
    cruise_speed: float = 4.0  # m/s
    goal_tolerance: float = 2.0  # metres from the goal that count as reached
    goal_search: float = 1.5  # metres: while the goal's cell is blocked, D* Lite plans to one
    goal_tries: int = 2  # this near it instead, trying at most this many cells a tick
    max_time: float = 180.0  # simulated seconds before a run is given up
    stall_time: float = 25.0  # seconds without moving `stall_progress` metres: failure
    stall_progress: float = 1.0  # metres
    detour_time: float = 90.0  # seconds without getting `stall_progress` nearer the goal
    world_margin: float = 1.0  # metres: nearer the simulated world's edge, the vehicle left it
    map_update: str = "log_odds"  # the grid's fusion rule: evidence accumulates over frames
    map_p_miss: float = 0.3  # log_odds: a free verdict weighs as much as an obstacle's (0.7)
    map_range: float = 15.0  # metres: farther points are not mapped (far labels are unreliable)
    obstacle_range: float = 8.0  # metres: farther points labelled not drivable are not mapped
    overhead_clearance: float = 2.0  # metres above the ground: higher points (crowns) go unmapped
    hazard_step: float = 0.2  # metres between 8-neighbours' lowest points: a step (geometry)
    hazard_spread: float = 0.3  # metres between a cell's lowest and highest point: a wall
    hazard_min_points: int = 2  # cells with fewer points are not judged by the geometric check
    hazard_grow: int = 2  # cells: the geometric check's hazards are grown by this many each way
    hazard_shadow: int = 8  # cells: ... and this many into cells never seen (a ditch's near side)
    unknown_cost: float = 1.0  # D* Lite's multiplier for cells never seen (1: optimistic)
    cost_weight: float = 2.0  # D* Lite's cost map: extra cost per metre beside obstacles...
    cost_decay: float = 1.5  # 1/m: ... falling off this fast with distance ...
    cost_reach: float = 2.5  # metres: ... to nothing this far beyond the grown obstacles
    replan_margin: float = 0.15  # keep the global path unless blocked or 15 % (+ slack) longer
    replan_slack: float = 2.0  # metres: that slack
    replan_reach: int = 3  # cells: ... and only while it passes this near the vehicle
    local_window: float = 30.0  # metres: Hybrid A*'s square window along the global path
    local_max_age: float = 1.0  # seconds a local trajectory is kept while clear (manoeuvres:
    local_keep_remaining: float = 6.0  # till done) and longer than this many metres
    manoeuvre_keep_remaining: float = 0.5  # metres: a manoeuvre is kept while more is left
    clear_check_stride: int = 5  # every n-th pose of a kept trajectory is checked for collision
    # Hybrid A*'s budgets are expansions, so that a run's plans do not depend on how busy the
    # machine is; the time limits only bound a search on a machine far slower than expected.
    local_expansions: int = 6000  # per Hybrid A* search (about 0.4 s here)
    local_time_limit: float = 1.5  # seconds per Hybrid A* search, at most
    local_retry: float = 1.0  # seconds a stopped vehicle waits after a failed search
    tight_expansions: int = 25000  # for the margin-free search of a stopped vehicle (1.5 s)
    tight_time_limit: float = 5.0  # seconds for that search, at most
    tight_retry: float = 2.0  # seconds between two such searches (they are long)
    stopped_speed: float = 0.1  # m/s: below this the vehicle counts as stopped for them
    unstuck_clearance: float = 0.1  # metres around the footprint freed for the way out they plan
    footprint_spacing: float = 0.1  # metres between footprint points: the cells under it are free
    plan_steer: float = 0.45  # rad: Hybrid A*'s steering limit, under the vehicle's 0.5
    plan_margin: float = 0.25  # metres added around the footprint Hybrid A* plans with
    smooth_sigma: float = 0.5  # metres: local trajectories are smoothed this much (0: not)
    obstacle_weight: float = 1.0  # Hybrid A*'s cost per metre driven near obstacles
    obstacle_distance: float = 1.0  # metres from the footprint at which that cost falls to 0
    recovery_after: float = 3.0  # seconds without a plan before label obstacles nearby go
    recovery_radius: float = 12.0  # metres around the vehicle whose label obstacles go
    recovery_moved: float = 2.0  # metres: nearer where the last recovery ran, the next one
    backup_distance: float = 4.0  # metres a recovery backs up along the driven trail, at most
    backup_min: float = 0.8  # metres: a shorter clear way back (or on) is not taken
    creep_distance: float = 2.0  # metres a recovery creeps forward for another view, at most
    backup_speed: float = 1.0  # m/s while backing up
    backup_follow: float = 1.5  # metres: a global path this near the trail leads back along it
    trail_length: float = 30.0  # metres of driven trail kept for backing up
    guard_margin: float = 0.3  # metres past the braking distance the collision monitor looks
    blind_backup: float = 0.6  # metres a plan may back up over ground never seen
    fault_slowdown: float = 0.5  # speed factor while perception is failing
    fault_stop_after: float = 3.0  # seconds of failing perception before the vehicle stops
    track_agreement: float = 0.9  # the tracker asks again below this agreement (IoU)
    track_min_area: float = 0.5  # ... or when the area falls below this share of the asked one
    track_min_fraction: float = 0.005  # ... or below this share of the image
    track_max_age: int = 60  # ... or this many frames after it last asked (0: no limit)
    track_flow_width: int = 320  # pixels: the classical tracker's optical flow runs this wide
    unjudged_unknown: bool = True  # pixels in no numbered mask add nothing to the map
    geometry: bool = True  # the geometric check (steps, walls, ditches) on top of the labels
    prompt: str = "specific-mnp-collage"  # the VLM prompt (offroad.vlm.prompts)
    prompt_set: str = "paper"  # its wording: the paper's, or "offroad" (this project's)
    # (the prompt, its set, task and terrain are checked by NavStack, which builds the text)
    task: str = "open trail"  # what the prompt asks for
    terrain: tuple[str, ...] | None = None  # what a Specific prompt names (None: the task's)

    def __post_init__(self) -> None:
        for name in (
            "dt",
            "cruise_speed",
            "goal_tolerance",
            "max_time",
            "stall_time",
            "stall_progress",
            "detour_time",
            "map_range",
            "obstacle_range",
            "overhead_clearance",
            "local_window",
            "local_time_limit",
            "local_retry",
            "local_max_age",
            "local_keep_remaining",
            "fault_stop_after",
            "plan_steer",
            "tight_time_limit",
            "recovery_after",
            "recovery_radius",
            "backup_distance",
            "backup_min",
            "backup_speed",
            "backup_follow",
            "unknown_cost",
            "trail_length",
            "guard_margin",
            "recovery_moved",
            "creep_distance",
            "obstacle_distance",
            "stopped_speed",
            "tight_retry",
            "unstuck_clearance",
            "footprint_spacing",
            "world_margin",
        ):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v > 0 and v < float("inf")):
                raise ValueError(f"{name}: expected a positive number, got {v!r}")
        for name in ("blind_backup", "smooth_sigma", "goal_search"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and 0 <= v < float("inf")):
                raise ValueError(f"{name}: expected a number >= 0, got {v!r}")
        if not (isinstance(self.perception_every, int) and self.perception_every >= 1):
            raise ValueError(
                f"perception_every: expected a positive integer, got {self.perception_every!r}"
            )
        for name, low in (
            ("replan_reach", 0),
            ("goal_tries", 0),
            ("track_max_age", 0),
            ("clear_check_stride", 1),
            ("local_expansions", 1),
            ("tight_expansions", 1),
        ):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= low):
                raise ValueError(f"{name}: expected an integer >= {low}, got {v!r}")
        if not (0.0 <= self.fault_slowdown <= 1.0):
            raise ValueError(
                f"fault_slowdown: expected a fraction in [0, 1], got {self.fault_slowdown!r}"
            )


@dataclass(frozen=True)
class ControlConfig:
    """The path follower (`offroad.control.PathFollower`): the Stanley steering law, the PID on
    the speed, and the speed profile it drives toward. The vehicle's own limits (wheelbase,
    steering, acceleration, speeds) come from its `BicycleParams`."""

    stanley_k: float = 1.0  # 1/s: steer = heading error + arctan(k * e / (softening + |v|))
    stanley_softening: float = 1.0  # m/s added to the speed in that law (sane near standstill)
    speed_kp: float = 3.0  # 1/s: m/s^2 of acceleration per m/s of speed error
    speed_ki: float = 0.6  # 1/s^2: per metre of integrated speed error
    speed_kd: float = 0.0  # m/s^2 per m/s^2 of the measured speed's rate
    speed_i_limit: float = 1.0  # m/s^2: the integral term's bound
    feedforward_lead: float = 0.2  # metres: the PID's feed-forward keeps to the profile this far
    max_lateral_accel: float = 1.5  # m/s^2: the profile's speed on a curve of curvature kappa
    goal_decel: float = 1.0  # m/s^2: the profile's braking toward each cusp and the end
    goal_accel: float = 1.0  # m/s^2: the profile's speed-up after each slow stretch and cusp
    goal_tolerance: float = 0.1  # metres along the path from a run's end that count as there
    stop_speed: float = 0.05  # m/s: at most this counts as stopped (the next run may start)
    creep_speed: float = 0.3  # m/s: the least target speed before a run's end
    slow_for_steering: bool = True  # slow where the steering cannot follow the path's swings
    steer_window: float = 0.3  # metres within which the steering must catch up with the path
    align_at_start: bool = True  # at standstill, turn the wheels before moving off
    steer_tolerance: float = 0.05  # rad: how near Stanley's command the wheels must be first
    window: int = 40  # path segments ahead of the last match the nearest-point searches look
    behind: int = 5  # segments behind it
