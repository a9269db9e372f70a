"""The navigation stack's perception ticks recorded for the Rerun viewer (rerun-sdk, the
optional `rerun` extra): to an .rrd file, live over gRPC to a viewer, or both.

`RerunRecorder` is a snapshot consumer (`NavStack`'s `on_snapshot`): every tick it is handed
goes on the `tick` timeline (and `sim_time`, the stack's seconds), as these entities:

    camera/image            the camera frame (JPEG)
    camera/masks            the numbered masks, as a segmentation image of their numbers
    camera/numbers          each mask's number at its anchor
    camera/drivable         the drivable mask the tick used (the reasoner's, or tracked)
    reasoner/asked          1 on a tick that asked the reasoner, else 0
    world/cloud             the labelled point cloud (map frame; every `cloud_stride`-th pixel
                            each way): drivable, not drivable
    world/grid              the occupancy grid (free, occupied, unknown, hazard), map frame
    world/global_path       D* Lite's global path (empty when there is none)
    world/local_trajectory  Hybrid A*'s local trajectory (empty when there is none)
    world/vehicle/pose      the vehicle's rear axle and heading, an arrow its length long
    world/vehicle/footprint the vehicle's rectangle
    stages/<stage>          milliseconds spent in each stage since the tick before
    faults/<kind>           faults of each kind since the tick before
    faults/total            all of them

and, on the ticks they happen, `reasoner/answer` (the numbers it named: "asked: 3, 5") and
`faults/log` (each fault's message). The goal is logged once (`world/goal`, static), with the
class colours and a default layout of the views. Planar things (grid, paths, vehicle) lie at
z = 0; the cloud keeps its heights.
"""

from __future__ import annotations

import socket
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from offroad.files import check_folder
from offroad.legend import GRID_RGB
from offroad.planner import FREE, OCCUPIED, UNKNOWN
from offroad.stack import NavStack, Snapshot
from offroad.vehicle import footprint_at

if TYPE_CHECKING:
    import rerun as rr

APPLICATION = "offroad"
TIMELINE = "tick"
# The fault kinds `offroad.stack` records: each gets a series from the first tick on (a kind not
# listed gets one from the tick it first occurs).
FAULT_KINDS = (
    "reasoner",
    "nothing drivable",
    "no points",
    "no global path",
    "no local plan",
    "collision ahead",
    "recovery",
)
# Cell colours (RGB) of world/grid, as offroad's grid pictures draw them.
GRID_COLOURS = {k: GRID_RGB[k] for k in ("free", "occupied", "unknown", "hazard")}
DRIVABLE_RGB = (0, 230, 60)
NOT_DRIVABLE_RGB = (230, 60, 30)
PATH_RGB = GRID_RGB["path"]
TRAJECTORY_RGB = GRID_RGB["trajectory"]
VEHICLE_RGB = GRID_RGB["vehicle"]
FOOTPRINT_RGB = (255, 220, 0)
EXTRA = "pip install 'offroad[rerun]'"


def _rerun() -> Any:
    """The rerun module, or an ImportError that says how to install it."""
    try:
        import rerun
    except ImportError as e:
        raise ImportError(f"--rerun: needs rerun-sdk ({EXTRA}): {e}") from None
    return rerun


def entity(name: str) -> str:
    """A series' entity path part for `name` (a stage or a fault kind): spaces as underscores."""
    return name.replace(" ", "_")


def blueprint() -> Any:
    """The default layout: the camera (image, masks, drivable, numbers) with the reasoner's
    answers under it, the world in 3D, and the stage timings and faults as time series."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin="camera", name="camera"),
                rrb.TextLogView(origin="reasoner", name="reasoner"),
                row_shares=[3, 1],
            ),
            rrb.Spatial3DView(origin="world", name="map"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="stages", name="stage ms"),
                rrb.TimeSeriesView(origin="faults", name="faults"),
            ),
            column_shares=[3, 3, 2],
        ),
        collapse_panels=True,
    )


@dataclass
class RerunRecorder:
    """Logs every perception tick handed to it (see the module's text) to `recording` (a
    `rerun.RecordingStream`). `cloud_stride` thins the cloud: every n-th pixel each way."""

    recording: rr.RecordingStream
    cloud_stride: int = 4
    ticks: int = 0
    _stage_seen: dict[str, int] = field(default_factory=dict)
    _faults_seen: int = 0
    _kinds: list[str] = field(default_factory=lambda: list(FAULT_KINDS))

    def __post_init__(self) -> None:
        if not (isinstance(self.cloud_stride, int) and self.cloud_stride >= 1):
            raise ValueError(
                f"cloud_stride: expected a positive integer, got {self.cloud_stride!r}"
            )
        rr = _rerun()
        rec = self.recording
        rec.log(
            "camera/drivable",
            rr.AnnotationContext(
                [(0, "not drivable", (0, 0, 0, 0)), (1, "drivable", (*DRIVABLE_RGB, 255))]
            ),
            static=True,
        )
        rec.log(
            "world/cloud",
            rr.AnnotationContext(
                [(0, "drivable", DRIVABLE_RGB), (1, "not drivable", NOT_DRIVABLE_RGB)]
            ),
            static=True,
        )

    def __call__(self, nav: NavStack, snap: Snapshot) -> None:
        rr = _rerun()
        rec = self.recording
        if self.ticks == 0:
            rec.log(
                "world/goal",
                rr.Points3D([[*nav.goal, 0.0]], radii=0.5, colors=[(0, 230, 255)], labels=["goal"]),
                static=True,
            )
        rec.set_time(TIMELINE, sequence=self.ticks)
        rec.set_time("sim_time", duration=float(snap.t))
        self.ticks += 1
        self._camera(rr, snap)
        self._world(rr, nav, snap)
        self._series(rr, nav, snap)

    def _camera(self, rr: Any, snap: Snapshot) -> None:
        rec, rgb = self.recording, snap.frame.rgb
        rec.log("camera/image", rr.Image(rgb).compress(jpeg_quality=85))
        seg = snap.segmentation
        if seg is None:
            rec.log("camera/masks", rr.Clear(recursive=False))
            rec.log("camera/numbers", rr.Clear(recursive=False))
        else:
            regions = seg.regions
            numbers = np.zeros(rgb.shape[:2], np.uint16)
            # The fine masks tile the image, as the overlay tints them; a coarse mask (a union
            # of fine ones) shows as its number only.
            fine = regions.fine
            for mask, number in zip(fine.masks, fine.ids, strict=True):
                numbers[mask] = int(number)  # the later mask wins, as the overlay draws them
            rec.log("camera/masks", rr.SegmentationImage(numbers, opacity=0.45, draw_order=1.0))
            rec.log(
                "camera/numbers",
                rr.Points2D(
                    np.asarray(regions.anchors, np.float32).reshape(-1, 2),
                    labels=[str(int(i)) for i in regions.ids],
                    radii=2.0,
                    colors=[(255, 255, 255)],
                    draw_order=3.0,
                ),
            )
        rec.log(
            "camera/drivable",
            rr.SegmentationImage(snap.drivable.astype(np.uint8), opacity=0.5, draw_order=2.0),
        )
        rec.log("reasoner/asked", rr.Scalars(1.0 if snap.asked else 0.0))
        if snap.asked:
            if snap.answer is None:
                text, level = "asked: no usable answer", "WARN"
            else:
                text, level = "asked: " + (", ".join(map(str, snap.answer)) or "none"), "INFO"
            rec.log("reasoner/answer", rr.TextLog(text, level=level))

    def _world(self, rr: Any, nav: NavStack, snap: Snapshot) -> None:
        rec, grid = self.recording, nav.grid
        k = self.cloud_stride
        points = np.asarray(snap.frame.points[::k, ::k], np.float32).reshape(-1, 3)
        labels = (~snap.drivable[::k, ::k]).reshape(-1).astype(np.uint16)
        seen = np.isfinite(points).all(axis=1)
        rec.log("world/cloud", rr.Points3D(points[seen], class_ids=labels[seen], radii=0.04))
        values = grid.to_array()
        image = np.empty((*values.shape, 3), np.uint8)
        image[:] = GRID_COLOURS["unknown"]
        image[values == FREE] = GRID_COLOURS["free"]
        image[values == OCCUPIED] = GRID_COLOURS["occupied"]
        image[nav.mapper.hazard] = GRID_COLOURS["hazard"]
        image[(values != FREE) & (values != OCCUPIED) & (values != UNKNOWN)] = (200, 200, 200)
        h, w = values.shape
        rec.log(
            "world/grid",
            rr.GridMap(
                # Row 0 is the grid's first row (iy = 0, at the origin): the map's lower edge.
                data=np.ascontiguousarray(image).tobytes(),
                format=rr.components.ImageFormat(
                    width=w, height=h, color_model="RGB", channel_datatype="U8"
                ),
                cell_size=grid.cell_size,
                translation=[grid.origin[0], grid.origin[1], 0.0],
            ),
        )
        strips = []
        if snap.global_path is not None and len(snap.global_path):
            xy = grid.cells_to_world(np.ascontiguousarray(snap.global_path, dtype=np.int64))
            strips.append(np.column_stack([xy, np.full(len(xy), 0.05)]))
        rec.log("world/global_path", rr.LineStrips3D(strips, colors=[PATH_RGB], radii=0.08))
        strips = []
        if snap.local is not None and len(snap.local):
            xy = snap.local[:, :2]
            strips.append(np.column_stack([xy, np.full(len(xy), 0.1)]))
        rec.log(
            "world/local_trajectory", rr.LineStrips3D(strips, colors=[TRAJECTORY_RGB], radii=0.06)
        )
        v = nav.vehicle
        x, y, heading = snap.pose
        rec.log(
            "world/vehicle/pose",
            rr.Arrows3D(
                origins=[[x, y, 0.15]],
                vectors=[[v.length * np.cos(heading), v.length * np.sin(heading), 0.0]],
                colors=[VEHICLE_RGB],
                radii=0.08,
            ),
        )
        corners = np.array(
            [
                (-v.rear_overhang, -v.width / 2),
                (v.length - v.rear_overhang, -v.width / 2),
                (v.length - v.rear_overhang, v.width / 2),
                (-v.rear_overhang, v.width / 2),
                (-v.rear_overhang, -v.width / 2),
            ]
        )
        ring = footprint_at(snap.pose, corners)
        rec.log(
            "world/vehicle/footprint",
            rr.LineStrips3D(
                [np.column_stack([ring, np.full(len(ring), 0.15)])],
                colors=[FOOTPRINT_RGB],
                radii=0.05,
            ),
        )

    def _series(self, rr: Any, nav: NavStack, snap: Snapshot) -> None:
        rec = self.recording
        for stage, seconds in nav.stage_seconds.items():
            seen = self._stage_seen.get(stage, 0)
            rec.log(f"stages/{entity(stage)}", rr.Scalars(1e3 * float(sum(seconds[seen:]))))
            self._stage_seen[stage] = len(seconds)
        new = nav.faults[self._faults_seen :]
        self._faults_seen = len(nav.faults)
        for f in new:
            if f.kind not in self._kinds:
                self._kinds.append(f.kind)
            rec.log("faults/log", rr.TextLog(f"{f.kind}: {f.message}", level="WARN"))
        for kind in self._kinds:
            rec.log(f"faults/{entity(kind)}", rr.Scalars(sum(f.kind == kind for f in new)))
        rec.log("faults/total", rr.Scalars(len(new)))


@dataclass
class RerunOutput:
    """Where a run's recording goes: `path` (an .rrd file, written under a temporary name
    until `close` names it) and/or a gRPC server on `port` a viewer connects to (`url`)."""

    recording: rr.RecordingStream
    recorder: RerunRecorder
    path: Path | None
    url: str | None

    @property
    def _partial(self) -> Path:
        assert self.path is not None
        return self.path.with_name(self.path.name + ".part")

    def close(self, ok: bool = True) -> None:
        """Flushes and ends the recording (the gRPC server stops with it); the .rrd gets its
        name when `ok`, else the part written is removed."""
        self.recording.flush()
        self.recording.disconnect()
        if self.path is None:
            return
        if ok:
            self._partial.replace(self.path)
        else:
            self._partial.unlink(missing_ok=True)


def check_rrd_path(path: Path, arg: str = "--rerun") -> None:
    """A ValueError naming `arg` unless `path` can be an .rrd file: it ends in .rrd, is no
    folder, and its folder can exist."""
    if path.suffix != ".rrd":
        raise ValueError(f"{arg}: expected a file name ending in .rrd, got {path}")
    if path.is_dir():
        raise ValueError(f"{arg}: {path} is a folder, expected an .rrd file")
    check_folder(path.parent, arg)


def open_output(
    path: Path | None = None,
    serve_port: int | None = None,
    name: str = "offroad run",
    cloud_stride: int = 4,
) -> RerunOutput:
    """A recording of a run to the .rrd file `path` and/or served over gRPC on `serve_port`
    (all interfaces; a viewer connects with `rerun --connect URL`), with its recorder. A
    ValueError names the argument that cannot be used; an ImportError says how to install
    rerun-sdk."""
    if path is None and serve_port is None:
        raise ValueError("--rerun, --rerun-serve: expected a file, a port or both")
    if path is not None:
        check_rrd_path(path)
    if serve_port is not None and not (1 <= serve_port <= 65535):
        raise ValueError(f"--rerun-port: expected a port in 1..65535, got {serve_port}")
    rr = _rerun()
    recording = rr.RecordingStream(APPLICATION, send_properties=True)
    recording.send_recording_name(name)
    sinks = []
    url = None
    if path is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(path.with_name(path.name + ".part"))))
        except (OSError, ValueError, RuntimeError) as e:
            raise ValueError(f"--rerun: cannot write {path}: {e}") from None
    if serve_port is not None:
        # The server binds its port in a thread of its own and only logs when it cannot (the
        # run would go on unseen): the port is tried here first.
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
            try:
                probe.bind(("0.0.0.0", serve_port))
            except OSError as e:
                raise ValueError(
                    f"--rerun-port: cannot serve on port {serve_port}: {e.strerror or e}"
                ) from None
        server = rr.GrpcServerSink(port=serve_port)
        sinks.append(server)
        # It listens on every interface; a viewer on this machine connects through this one.
        url = server.uri.replace("://0.0.0.0:", "://127.0.0.1:")
    recording.set_sinks(*sinks, default_blueprint=blueprint())
    return RerunOutput(recording, RerunRecorder(recording, cloud_stride), path, url)


__all__ = [
    "FAULT_KINDS",
    "TIMELINE",
    "RerunOutput",
    "RerunRecorder",
    "blueprint",
    "check_rrd_path",
    "entity",
    "open_output",
]
