"""Every default of the local planner and the vehicle has one home, the Rust core's `Default`s:
what Python reports for `HybridAStar()`'s options, `VehicleParams()` and the simulator's
`BicycleParams()` equals those defaults as the core gives them (`HybridAStar.default_options()`,
`VehicleParams.defaults()`, read straight from the `Default` impls, not through the
constructors), and passing None is the same as leaving an argument out."""

from __future__ import annotations

import pytest

from offroad.planner import HybridAStar, VehicleParams
from offroad.vehicle import BicycleParams

FIELDS = ("wheelbase", "max_steer", "length", "width", "rear_overhang")


def test_the_core_defaults_cover_every_option_and_field() -> None:
    assert set(HybridAStar.default_options()) == set(HybridAStar().options)
    assert set(VehicleParams.defaults()) == set(FIELDS)


def test_hybrid_options_default_to_the_core() -> None:
    defaults = HybridAStar.default_options()
    assert HybridAStar().options == defaults
    for name, value in defaults.items():
        assert type(HybridAStar().options[name]) is type(value), name


def test_vehicle_defaults_to_the_core() -> None:
    v = VehicleParams()
    assert {f: getattr(v, f) for f in FIELDS} == VehicleParams.defaults()
    assert HybridAStar().vehicle == v == HybridAStar(None).vehicle


def test_bicycle_defaults_to_the_core_vehicle() -> None:
    core = VehicleParams.defaults()
    b = BicycleParams()
    assert (b.wheelbase, b.max_steer) == (core["wheelbase"], core["max_steer"])
    assert BicycleParams.from_vehicle(VehicleParams()) == b


def test_none_is_the_default() -> None:
    nones = dict.fromkeys(HybridAStar.default_options())
    assert HybridAStar(None, **nones).options == HybridAStar.default_options()
    assert VehicleParams(**dict.fromkeys(FIELDS)) == VehicleParams()


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("heading_bins", 36),
        ("allow_reverse", False),
        ("heading_tolerance", 0.1),
        ("heuristic_weight", 1.0),
        ("goal_tolerance", 0.5),
        ("goal_clearance", 0.0),
    ],
)
def test_one_option_given_leaves_the_others_at_their_defaults(name: str, value: object) -> None:
    assert HybridAStar(**{name: value}).options == HybridAStar.default_options() | {name: value}


@pytest.mark.parametrize(("name", "value"), [("wheelbase", 2.5), ("rear_overhang", 0.0)])
def test_one_field_given_leaves_the_others_at_their_defaults(name: str, value: float) -> None:
    v = VehicleParams(**{name: value})
    assert {f: getattr(v, f) for f in FIELDS} == VehicleParams.defaults() | {name: value}
