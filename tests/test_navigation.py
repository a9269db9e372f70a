"""The closed loop: a short run reaches its goal the same way every time, the geometric check
keeps the vehicle out of the ditch the labels call drivable, failing reasoners and empty frames
never crash a run, the demo writes its outputs, and the Gymnasium environment passes
gymnasium's checker; and the stack runs with what `offroad.config` says."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from offroad.config import ControlConfig, NavConfig, PerceptionConfig
from offroad.navigation import Navigator
from offroad.perception.segmenters import make_segmenter
from offroad.perception.tracking import FlowPropagator
from offroad.planner import OCCUPIED, VehicleParams
from offroad.sim.camera import CameraParams
from offroad.sim.world import build
from offroad.stack import NavStack
from offroad.vlm.specs import make_reasoner
from offroad.vlm.types import Answer, Query


def navigator(
    name: str, reasoner: object = None, camera: CameraParams | None = None, **cfg: object
) -> Navigator:
    """A run of scenario `name` (seed 0) with the classical segmenter, `reasoner` (default: the
    oracle), the `camera` and a NavConfig of `cfg`."""
    world, scen = build(name, 0)
    return Navigator(
        world,
        scen,
        make_segmenter("classical"),
        reasoner or make_reasoner("oracle"),  # type: ignore[arg-type]
        config=NavConfig(**cfg),  # type: ignore[arg-type]
        camera=camera,
    )


def test_short_run_reaches_the_goal_the_same_every_time() -> None:
    runs = [navigator("short").run() for _ in range(2)]
    for r in runs:
        assert r.reached, r.reason
        assert r.reasoner_calls >= 1 and r.perception_ticks > r.reasoner_calls
        assert r.distance > 25.0
    a, b = runs
    assert (a.sim_time, a.distance, a.reasoner_calls) == (b.sim_time, b.distance, b.reasoner_calls)
    assert np.array_equal(a.track, b.track)
    m = a.metrics()
    assert m["reached"] is True and m["reason"] == "reached the goal"
    assert set(m["stages"]) >= {"render", "segment", "track", "map", "global", "local", "control"}


def test_geometric_check_keeps_the_vehicle_out_of_the_ditch() -> None:
    # The oracle calls the ditch drivable (it looks like the trail's dirt): without the
    # geometric check the vehicle drives into it, with it the ditch is mapped and avoided.
    blind = navigator("ditch-near", geometry=False, max_time=15.0).run()
    assert not blind.reached and blind.reason.startswith("hit a hazard")
    assert 70.0 < blind.track[-1, 2] < 76.0  # at the ditch (y = 75 m on trail A)
    seeing = navigator("ditch-near", geometry=True, max_time=15.0)
    r = seeing.run()
    assert not r.reason.startswith("hit a hazard"), r.reason
    assert r.hazard_cells > 100
    assert seeing.state.y < 74.0 or r.reached


class Flaky:
    """A reasoner that raises on every third call and otherwise answers like the oracle."""

    name = "flaky"

    def __init__(self) -> None:
        self.inner = make_reasoner("oracle")
        self.calls = 0

    def choose(self, query: Query) -> Answer:
        self.calls += 1
        if self.calls % 3 == 0:
            raise TimeoutError("the model did not answer in time")
        return self.inner.choose(query)


class Outage:
    """A reasoner whose server does not answer from its 3rd call until simulated time `until`,
    then answers like the oracle."""

    name = "outage"

    def __init__(self, nav_clock: list[float], until: float) -> None:
        self.inner = make_reasoner("oracle")
        self.clock, self.until = nav_clock, until
        self.calls = 0

    def choose(self, query: Query) -> Answer:
        self.calls += 1
        if self.calls >= 3 and self.clock[0] < self.until:
            raise TimeoutError("the server did not answer")
        return self.inner.choose(query)


class Forgetful(FlowPropagator):
    """Loses the track every frame, so that every tick asks the reasoner (the tick's segments
    can make a carried mask agree exactly, so `track_agreement=1.0` alone does not)."""

    def step(self, image: np.ndarray, segments: np.ndarray | None = None) -> np.ndarray:
        mask = super().step(image, segments)
        self.agreement = 0.0
        return mask


def asking_every_tick(nav: Navigator) -> Navigator:
    """`nav` with a tracker that asks the reasoner on every tick."""
    nav.tracker = nav._new_tracker(Forgetful(nav.segmenter, work_width=nav.config.track_flow_width))
    return nav


def test_a_reasoner_failing_every_third_call_never_crashes_a_run() -> None:
    r = asking_every_tick(navigator("short", reasoner=Flaky(), max_time=60.0)).run()
    kinds = {f.kind for f in r.faults}
    assert "reasoner" in kinds
    assert r.reached, r.reason


def test_a_ten_second_outage_slows_then_stops_and_the_run_goes_on() -> None:
    clock = [0.0]
    nav = asking_every_tick(navigator("short", max_time=60.0))
    nav.reasoner = Outage(clock, until=12.0)
    speeds = []
    while True:
        clock[0] = nav.t
        if not nav.step():
            break
        speeds.append((nav.t, abs(nav.state.speed), nav.fault_since))
    r = nav.outcome
    assert r is not None
    faults = [f for f in nav.faults if f.kind == "reasoner"]
    assert faults and faults[0].message == "TimeoutError: the server did not answer"
    # stopped while the outage lasted (after fault_stop_after), moving again after it
    stopped = [v for t, v, since in speeds if since is not None and t - since > 4.0 and t < 12.0]
    assert stopped and max(stopped) < 0.05
    assert max(v for t, v, _ in speeds if t > 14.0) > 1.0
    assert r[0], r[1]


class NothingDrivable:
    """A reasoner that answers, from its 2nd call on, that nothing in view is drivable."""

    name = "nothing"

    def __init__(self) -> None:
        self.inner = make_reasoner("oracle")
        self.calls = 0

    def choose(self, query: Query) -> Answer:
        self.calls += 1
        if self.calls >= 2:
            return Answer(
                [], np.zeros(query.image.shape[:2], bool), raw="", failure="no drivable area"
            )
        return self.inner.choose(query)


def test_nothing_drivable_in_view_is_mapped_as_blocked_not_a_stop() -> None:
    # "No drivable area" is an answer: the view is mapped as obstacles (the vehicle must not
    # drive into it) and the speed limit stays (the planners may find a way elsewhere). As a
    # perception failure it stopped the vehicle for good, facing the same view.
    nav = asking_every_tick(navigator("short", max_time=6.0))
    nav.reasoner = NothingDrivable()
    r = nav.run()
    kinds = {f.kind for f in r.faults}
    assert "nothing drivable" in kinds and "reasoner" not in kinds
    assert nav.fault_since is None or nav.speed_limit() > 0.0
    ahead = nav.grid.world_to_cells(
        np.array(
            [
                [
                    nav.state.x + 5.0 * np.cos(nav.state.heading),
                    nav.state.y + 5.0 * np.sin(nav.state.heading),
                ]
            ]
        )
    )[0]
    assert nav.grid.to_array()[ahead[1], ahead[0]] == OCCUPIED  # the view, mapped blocked
    assert not r.reason.startswith("hit a hazard")


def test_a_frame_with_no_points_is_a_fault_not_a_crash() -> None:
    # the ground starts 2.8 m ahead: no returns
    nav = navigator("short", camera=CameraParams(max_range=1.0), max_time=3.0)
    r = nav.run()
    assert not r.reached and "time limit" in r.reason
    assert any(f.kind == "no points" for f in r.faults)
    assert r.distance < 1.0  # it never had a map to drive on


def test_demo_writes_pictures_animation_and_metrics(tmp_path: Path) -> None:
    from PIL import Image

    from offroad.demo import run_demo

    out = run_demo(tmp_path, "short", "oracle", record_every=4)
    for p in (out.world_png, out.grid_png, out.animation, out.metrics):
        assert p.exists() and p.stat().st_size > 0
    m = json.loads(out.metrics.read_text())
    assert m["reached"] is True and m["scenario"] == "short"
    with Image.open(out.animation) as gif:
        assert gif.n_frames >= 5


def test_gymnasium_environment_passes_check_env() -> None:
    from gymnasium.utils.env_checker import check_env

    from offroad.sim.env import OffroadEnv

    env = OffroadEnv("short", camera=CameraParams(width=160, height=90), max_steps=20)
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert obs["image"].shape == (90, 160, 3) and obs["state"].shape == (7,)
    total = 0.0
    for _ in range(10):
        obs, reward, terminated, truncated, info = env.step(np.array([0.0, 1.5], np.float32))
        total += reward
        assert not terminated
    assert total > 0.5  # driving straight ahead along the trail gets closer to the goal
    with pytest.raises(ValueError, match="^action"):
        env.step(np.array([np.nan, 0.0]))


def test_oracle_on_simulated_scenes() -> None:
    # The oracle answers from the simulator's labels: on frames along trail A, the union of
    # the masks it picks covers the drivable ground within 15 m closely; with its error model
    # it drops or adds masks, the same way for the same seed.
    from offroad.perception.pipeline import segment_frame
    from offroad.sim.camera import render
    from offroad.vlm.ask import ask

    world, _ = build("trail-north", 0)
    a = world.trails["A"]
    segmenter = make_segmenter("classical")
    ious, noisy = [], []
    for y in (10.0, 35.0, 80.0, 95.0):
        k = int(np.argmin(np.abs(a[:, 1] - y)))
        d = a[k + 3] - a[k - 3]
        pose = (float(a[k, 0]), float(a[k, 1]), float(np.arctan2(d[1], d[0])))
        f = render(world, pose)
        seg = segment_frame(segmenter, f.rgb)
        near = np.hypot(f.points[..., 0] - pose[0], f.points[..., 1] - pose[1]) < 15.0
        answer = ask(make_reasoner("oracle"), f.rgb, seg, labels=f.drivable)
        assert answer.failure is None and answer.ids
        m, t = answer.mask, f.drivable
        ious.append((m & t & near).sum() / ((m | t) & near).sum())
        runs = [ask(make_reasoner("oracle:0.3:7"), f.rgb, seg, labels=t).ids for _ in range(2)]
        assert runs[0] == runs[1]
        noisy.append(runs[0] != answer.ids)
    print("oracle IoU within 15 m:", np.round(ious, 3))
    assert min(ious) > 0.8 and float(np.mean(ious)) > 0.88, ious
    assert any(noisy)


def test_a_global_plan_that_becomes_impossible_stops_the_vehicle() -> None:
    nav = navigator("short", max_time=12.0)
    while nav.t < 2.0:
        nav.step()
    assert nav.global_path is not None
    # Wall the goal in: a ring of occupied cells 3-4 m round it.
    gx, gy = nav.goal_cell
    r0, r1 = int(3.0 / nav.grid.cell_size), int(4.0 / nav.grid.cell_size)
    ring = np.array(
        [
            (gx + dx, gy + dy)
            for dx in range(-r1, r1 + 1)
            for dy in range(-r1, r1 + 1)
            if r0 * r0 <= dx * dx + dy * dy <= r1 * r1
        ]
    )
    nav.grid.set_cells(ring, 1)
    while nav.step():
        pass
    assert any(f.kind == "no global path" for f in nav.faults)
    assert nav.outcome is not None and not nav.outcome[0]
    assert abs(nav.state.speed) < 0.05  # it stopped, and the run ended without a crash


def configured(stack: NavStack) -> dict[str, object]:
    """The values the stack's components run with, by the configuration field each comes from
    (`NavConfig`'s, or `PerceptionConfig.tracker_reset`, or `ControlConfig`'s)."""
    mapper, tracker, follower = stack.mapper, stack.tracker, stack.follower
    check = mapper.geometry
    assert check is not None and isinstance(tracker.propagator, FlowPropagator)
    planners = (
        stack.local_planner,
        stack.tight_planner,
        stack.seen_planner,
        stack.seen_tight_planner,
        stack.forward_planner,
    )
    distances = {p.options["obstacle_distance"] for p in planners}
    weights = {p.options["obstacle_weight"] for p in planners}
    assert len(distances) == len(weights) == 1  # all three planners alike
    steer = {p.vehicle.max_steer for p in planners}
    assert len(steer) == 1
    return {
        "dt": stack.bicycle.dt,
        "cruise_speed": stack.bicycle.max_speed,
        "map_range": mapper.map_range,
        "obstacle_range": mapper.obstacle_range,
        "hazard_step": check.max_step,
        "hazard_spread": check.max_spread,
        "hazard_min_points": check.min_points,
        "hazard_grow": check.grow,
        "local_time_limit": stack.local_planner.options["time_limit"],
        "tight_time_limit": stack.tight_planner.options["time_limit"],
        "local_expansions": stack.local_planner.options["max_expansions"],
        "tight_expansions": stack.tight_planner.options["max_expansions"],
        "cost_weight": mapper.inflation.weight,
        "cost_decay": mapper.inflation.decay,
        "cost_reach": mapper.inflation.reach,
        "obstacle_distance": distances.pop(),
        "obstacle_weight": weights.pop(),
        "plan_steer": steer.pop(),
        "plan_margin": (stack.local_planner.vehicle.width - stack.vehicle.width) / 2,
        "track_agreement": tracker.min_agreement,
        "track_min_area": tracker.min_area,
        "track_min_fraction": tracker.min_fraction,
        "track_flow_width": tracker.propagator.work_width,
        "footprint_spacing": len(stack._fine_footprint),  # the points under it
        "tracker_reset": tracker.reset_every,
        "stanley_k": follower.stanley.k,
        "stanley_softening": follower.stanley.softening,
        "speed_kp": follower.speed_pid.kp,
        "speed_ki": follower.speed_pid.ki,
        "speed_i_limit": follower.speed_pid.i_limit,
        "goal_tolerance (control)": follower.goal_tolerance,
        "creep_speed": follower.creep_speed,
        "feedforward_lead": follower.feedforward_lead,
        "window": follower.window,
    }


def expected(nav: NavConfig, perception: PerceptionConfig, control: ControlConfig) -> dict:
    """What `configured` should find for these configurations."""
    from offroad.vehicle import footprint_points

    want: dict[str, object] = {}
    for name in (
        "dt",
        "cruise_speed",
        "map_range",
        "obstacle_range",
        "hazard_step",
        "hazard_spread",
        "hazard_min_points",
        "hazard_grow",
        "local_time_limit",
        "tight_time_limit",
        "local_expansions",
        "tight_expansions",
        "cost_weight",
        "cost_decay",
        "cost_reach",
        "obstacle_distance",
        "obstacle_weight",
        "plan_steer",
        "track_agreement",
        "track_min_area",
        "track_min_fraction",
        "track_flow_width",
    ):
        want[name] = getattr(nav, name)
    want["plan_margin"] = pytest.approx(nav.plan_margin)
    want["footprint_spacing"] = len(
        footprint_points(VehicleParams(), spacing=nav.footprint_spacing)
    )
    want["tracker_reset"] = perception.tracker_reset
    for name in ("stanley_k", "stanley_softening", "speed_kp", "speed_ki", "speed_i_limit"):
        want[name] = getattr(control, name)
    want["goal_tolerance (control)"] = control.goal_tolerance
    want["creep_speed"] = control.creep_speed
    want["feedforward_lead"] = control.feedforward_lead
    want["window"] = control.window
    return want


def test_the_stack_runs_with_what_offroad_config_says() -> None:
    """The defaults a user reads in `offroad.config` are the ones the stack's components get,
    and a changed value reaches its component."""

    def stack(**configs: object) -> NavStack:
        return NavStack(
            make_segmenter("classical"),
            make_reasoner("oracle"),
            (10.0, 10.0, 0.0),
            (60.0, 60.0),
            **configs,  # type: ignore[arg-type]
        )

    default = stack()
    assert configured(default) == expected(NavConfig(), PerceptionConfig(), ControlConfig())
    nav = NavConfig(
        dt=0.04,
        cruise_speed=3.0,
        map_range=12.0,
        obstacle_range=6.0,
        hazard_step=0.25,
        hazard_spread=0.35,
        hazard_min_points=3,
        hazard_grow=1,
        local_time_limit=0.3,
        tight_time_limit=1.2,
        local_expansions=5000,
        tight_expansions=20000,
        cost_weight=1.0,
        cost_decay=2.0,
        cost_reach=1.5,
        obstacle_distance=0.8,
        obstacle_weight=2.0,
        plan_steer=0.4,
        plan_margin=0.3,
        track_agreement=0.7,
        track_min_area=0.4,
        track_min_fraction=0.01,
        track_flow_width=240,
        footprint_spacing=0.2,
    )
    perception = PerceptionConfig(tracker_reset=10)
    control = ControlConfig(
        stanley_k=1.5,
        stanley_softening=0.5,
        speed_kp=2.0,
        speed_ki=0.5,
        speed_i_limit=0.8,
        goal_tolerance=0.15,
        creep_speed=0.2,
        feedforward_lead=0.3,
        window=30,
    )
    changed = stack(config=nav, perception=perception, control=control)
    got, want = configured(changed), expected(nav, perception, control)
    assert got == want
    assert all(got[k] != v for k, v in configured(default).items()), "every value changed"
    # The constants of the stack's own rules are read from its configuration as it runs.
    assert changed.config is nav and changed.perception is perception
    assert changed.follower.config is control
    world, _ = build("short", 0)
    edge = navigator("short", world_margin=world.size * world.resolution)
    edge.step()
    assert edge.outcome == (False, "left the world")
