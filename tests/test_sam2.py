"""The real SAM2 backend (`offroad.perception.sam2`) on a randomly initialised SAM2.1 tiny model:
shapes, one image-encoder pass per frame, batching, bad input, and the streaming propagator.

Needs the optional extra (torch + sam2); skipped without it. No weights are downloaded: the
model is built from the sam2 package's own config with random weights."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip(
    "torch", reason="the SAM2 backend needs torch (pip install 'offroad[sam2]')"
)
pytest.importorskip(
    "sam2", reason="the SAM2 backend needs the sam2 package (pip install 'offroad[sam2]')"
)

from sam2.build_sam import build_sam2, build_sam2_video_predictor  # noqa: E402

from offroad.perception.prompts import prompt_grid  # noqa: E402
from offroad.perception.sam2 import (  # noqa: E402
    Sam2Propagator,
    Sam2Segmenter,
    config_for_checkpoint,
)
from offroad.perception.segmenters import Segmenter, make_segmenter  # noqa: E402
from offroad.perception.tracking import Propagator  # noqa: E402
from sam2_helpers import count_encoder  # noqa: E402

TINY = "configs/sam2.1/sam2.1_hiera_t.yaml"
H, W = 96, 128


def _image(seed: int = 0) -> np.ndarray:
    """A small RGB frame with structure: a bright square on a gradient, plus noise."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W]
    img = np.stack([xx * 2, yy * 2, np.full_like(xx, 90)], axis=-1).astype(np.float64)
    img[20 + seed : 60 + seed, 30:80] = (230, 220, 40)
    img += rng.normal(0, 8, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def image_model():
    torch.manual_seed(0)
    return build_sam2(TINY, ckpt_path=None, device="cpu")


@pytest.fixture(scope="module")
def video_model():
    """The tiny video predictor at a 256 px input (stock: 1024) so that a stream of frames takes
    seconds on one CPU core; one test below runs the stock size."""
    torch.manual_seed(0)
    return build_sam2_video_predictor(
        TINY, ckpt_path=None, device="cpu", hydra_overrides_extra=["++model.image_size=256"]
    )


# ---- the segmenter --------------------------------------------------------------------------


def test_segment_one_bool_mask_per_prompt_at_image_size_with_one_encoder_pass(image_model):
    seg = Sam2Segmenter(None, model=image_model)
    assert isinstance(seg, Segmenter) and seg.name == "sam2"
    calls = count_encoder(image_model)
    image = _image()
    points = prompt_grid(H, W, n=8)
    masks = seg.segment(image, points)
    assert masks.shape == (64, H, W) and masks.dtype == np.bool_
    assert calls[0] == 1 and seg.encoder_passes == 1
    seg.segment(_image(1), points[:5])
    assert calls[0] == 2 and seg.encoder_passes == 2


def test_batches_cover_more_prompts_than_one_batch_and_match_one_big_batch(image_model):
    image = _image()
    points = prompt_grid(H, W, n=5)  # 25 prompts
    small = Sam2Segmenter(None, model=image_model, batch=7)  # batches of 7, 7, 7, 4
    calls = count_encoder(image_model)
    masks = small.segment(image, points)
    assert masks.shape == (25, H, W) and calls[0] == 1
    whole = Sam2Segmenter(None, model=image_model, batch=64).segment(image, points)
    # Row i belongs to prompt i however the prompts were batched. (SAM2's decoder treats the
    # prompts of a batch independently; only float rounding at the 0 threshold can differ.)
    assert (masks != whole).mean() < 1e-3
    # Each row is that prompt's mask: decoding a prompt alone gives its row.
    alone = small.segment(image, points[[3, 17]])
    assert (alone != masks[[3, 17]]).mean() < 1e-3


def test_the_highest_scoring_of_three_masks_is_kept(image_model):
    seg = Sam2Segmenter(None, model=image_model)
    image = _image()
    point = np.array([[64.0, 40.0]])
    got = seg.segment(image, point)[0]
    seg.predictor.set_image(image)
    masks, scores, _ = seg.predictor.predict(point, np.array([1]), multimask_output=True)
    assert masks.shape == (3, H, W)
    assert np.array_equal(got, masks[np.argmax(scores)] > 0)


def test_segment_rejects_bad_input_naming_the_argument(image_model):
    seg = Sam2Segmenter(None, model=image_model)
    image = _image()
    pts = np.array([[10.0, 10.0]])
    with pytest.raises(TypeError, match="image.*uint8"):
        seg.segment(image.astype(np.float32), pts)
    with pytest.raises(ValueError, match=r"image.*\(H, W, 3\)"):
        seg.segment(image[..., 0], pts)
    with pytest.raises(ValueError, match="points.*inside"):
        seg.segment(image, np.array([[W + 5.0, 10.0]]))
    with pytest.raises(ValueError, match="points.*inside"):
        seg.segment(image, np.array([[-1.0, 10.0]]))
    with pytest.raises(ValueError, match=r"points.*\(N, 2\)"):
        seg.segment(image, np.zeros((0, 2)))
    with pytest.raises(TypeError, match="points"):
        seg.segment(image, [[10.0, 10.0]])
    assert seg.encoder_passes == 0  # nothing was encoded for bad input


def test_constructor_rejects_bad_arguments_naming_them(image_model, video_model, tmp_path):
    with pytest.raises(FileNotFoundError, match="checkpoint.*no SAM2 checkpoint"):
        Sam2Segmenter(str(tmp_path / "missing.pt"))
    with pytest.raises(FileNotFoundError, match="checkpoint"):
        make_segmenter(f"sam2:{tmp_path / 'missing.pt'}")
    with pytest.raises(ValueError, match="checkpoint.*None"):
        Sam2Segmenter(None)
    junk = tmp_path / "sam2.1_hiera_tiny.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="checkpoint: could not load"):
        Sam2Segmenter(str(junk))
    with pytest.raises(ValueError, match="config: no sam2 config"):
        Sam2Segmenter(str(junk), "configs/sam2.1/no_such_model.yaml")
    with pytest.raises(ValueError, match="batch"):
        Sam2Segmenter(None, model=image_model, batch=0)
    with pytest.raises(TypeError, match="model"):
        Sam2Segmenter(None, model=object())
    with pytest.raises(TypeError, match="model.*video predictor"):
        Sam2Propagator(None, model=image_model)  # an image-only model has no video memory
    with pytest.raises(TypeError, match="device"):
        Sam2Segmenter(None, model=image_model, device=None)


def test_a_checkpoint_file_loads_through_the_spec_string(image_model, tmp_path):
    # The real loading path: a checkpoint file in SAM2's format ({"model": state_dict}), its
    # config found from its name, picked by the spec string the CLI takes.
    ckpt = tmp_path / "sam2.1_hiera_tiny.pt"
    torch.save({"model": image_model.state_dict()}, ckpt)
    seg = make_segmenter(f"sam2:{ckpt}")
    assert isinstance(seg, Sam2Segmenter)
    image, points = _image(), prompt_grid(H, W, n=3)
    expected = Sam2Segmenter(None, model=image_model).segment(image, points)
    assert np.array_equal(seg.segment(image, points), expected)
    # The wrong config for these weights is a clear error, not a silent mismatch.
    with pytest.raises(ValueError, match="checkpoint: could not load"):
        make_segmenter(f"sam2:{ckpt}:configs/sam2.1/sam2.1_hiera_s.yaml")


@pytest.mark.parametrize(
    ("name", "config"),
    [
        ("sam2.1_hiera_tiny.pt", "configs/sam2.1/sam2.1_hiera_t.yaml"),
        ("/w/sam2.1_hiera_small.pt", "configs/sam2.1/sam2.1_hiera_s.yaml"),
        ("sam2.1_hiera_base_plus.pt", "configs/sam2.1/sam2.1_hiera_b+.yaml"),
        ("sam2.1_hiera_large.pt", "configs/sam2.1/sam2.1_hiera_l.yaml"),
        ("sam2_hiera_large.pt", "configs/sam2/sam2_hiera_l.yaml"),
        ("my_finetune.pt", "configs/sam2.1/sam2.1_hiera_t.yaml"),
    ],
)
def test_config_follows_the_checkpoint_name_and_exists_in_the_sam2_package(name, config):
    from hydra import compose

    assert config_for_checkpoint(name) == config
    compose(config_name=config)  # the sam2 package ships it


def test_missing_torch_or_sam2_is_an_import_error_naming_the_extra(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "sam2", None)  # as if sam2 were not installed
    with pytest.raises(ImportError, match=r"offroad\[sam2\]"):
        Sam2Segmenter("whatever.pt")
    with pytest.raises(ImportError, match=r"offroad\[sam2\]"):
        Sam2Propagator("whatever.pt")


# ---- the propagator -------------------------------------------------------------------------


def _square_mask(seed: int = 0) -> np.ndarray:
    mask = np.zeros((H, W), dtype=bool)
    mask[20 + seed : 60 + seed, 30:80] = True
    return mask


def test_propagator_at_the_stock_input_size_one_frame_at_a_time():
    torch.manual_seed(0)
    model = build_sam2_video_predictor(TINY, ckpt_path=None, device="cpu")
    assert model.image_size == 1024
    prop = Sam2Propagator(None, model=model)
    calls = count_encoder(model)
    prop.start(_image(0), _square_mask(0))
    for k in range(1, 3):
        mask = prop.step(_image(k))
        assert mask.shape == (H, W) and mask.dtype == np.bool_
        assert calls[0] == 1 + k


def test_propagator_feeds_frames_one_at_a_time_one_encoder_pass_each(video_model):
    prop = Sam2Propagator(None, model=video_model)
    assert isinstance(prop, Propagator)
    calls = count_encoder(video_model)
    prop.start(_image(0), _square_mask(0))
    assert calls[0] == 1 and prop.frames_in_memory == 1
    for k in range(1, 5):
        mask = prop.step(_image(k))
        assert mask.shape == (H, W) and mask.dtype == np.bool_
        assert calls[0] == 1 + k and prop.encoder_passes == 1 + k
        assert prop.frames_in_memory == 1 + k


def test_start_frame_is_conditioned_on_the_given_mask(video_model):
    # SAM2 takes a start mask as that frame's output (use_mask_input_as_output_without_sam);
    # at the frame's size it is the mask again, up to the 1024 -> 256 -> frame resizes' edges.
    prop = Sam2Propagator(None, model=video_model)
    mask = _square_mask(0)
    prop.start(_image(0), mask)
    out = prop._state["output_dict_per_obj"][0]["cond_frame_outputs"][0]
    assert out["maskmem_features"] is not None  # encoded into memory
    _, video_res = video_model._get_orig_video_res_output(prop._state, out["pred_masks"])
    back = (video_res[0, 0] > 0).cpu().numpy()
    assert (back != mask).mean() < 0.02


def test_start_resets_memory(video_model):
    frames = [_image(k) for k in range(4)]
    fresh = Sam2Propagator(None, model=video_model)
    fresh.start(frames[0], _square_mask(0))
    expected = [fresh.step(f) for f in frames[1:]]

    reused = Sam2Propagator(None, model=video_model)
    reused.start(_image(7), _square_mask(5))
    for k in range(3):
        reused.step(_image(8 + k))
    reused.start(frames[0], _square_mask(0))
    assert reused.frames_in_memory == 1
    got = [reused.step(f) for f in frames[1:]]
    for a, b in zip(got, expected, strict=True):
        assert np.array_equal(a, b)


def test_memory_stays_bounded_on_a_long_stream_and_tracking_is_unchanged(video_model):
    # The window SAM2 attends to in the tiny config: 6 memories, 15 object pointers back.
    trimmed = Sam2Propagator(None, model=video_model)
    assert trimmed.window == 15
    everything = Sam2Propagator(None, model=video_model)
    everything.window = 10**9  # keep every frame's outputs, as the stock video predictor does
    frames = [_image(k % 6) for k in range(trimmed.window + 6)]
    trimmed.start(frames[0], _square_mask(0))
    everything.start(frames[0], _square_mask(0))
    for k, frame in enumerate(frames[1:], start=1):
        a, b = trimmed.step(frame), everything.step(frame)
        assert np.array_equal(a, b), f"frame {k}"
        assert trimmed.frames_in_memory == 1 + min(k, trimmed.window)  # start frame + window
        assert len(trimmed._state["images"]) == 1  # only the newest frame is held
    assert everything.frames_in_memory == len(frames)


def test_stream_matches_the_stock_video_predictor_on_a_whole_video(video_model, tmp_path):
    # The stock SAM2VideoPredictor, given the whole video up front (a folder of JPEG frames),
    # and the propagator, fed the same decoded frames one at a time, track the same masks.
    from PIL import Image

    n = 18  # longer than the object-pointer window, so trimming and num_frames both matter
    frames = []
    for k in range(n):
        Image.fromarray(_image(k % 6)).save(tmp_path / f"{k:05d}.jpg", quality=95)
        frames.append(np.asarray(Image.open(tmp_path / f"{k:05d}.jpg").convert("RGB")))
    mask = _square_mask(0)
    with torch.inference_mode():
        state = video_model.init_state(str(tmp_path))
        video_model.add_new_mask(state, frame_idx=0, obj_id=1, mask=mask)
        stock = {
            t: (m[0, 0] > 0).cpu().numpy() for t, _, m in video_model.propagate_in_video(state)
        }
    prop = Sam2Propagator(None, model=video_model)
    prop.start(frames[0], mask)
    assert set(prop._state) == set(state)  # the stream's state has the keys init_state makes
    for k in range(1, n):
        assert np.array_equal(prop.step(frames[k]), stock[k]), f"frame {k}"


def test_propagator_rejects_bad_input_naming_the_argument(video_model):
    prop = Sam2Propagator(None, model=video_model)
    with pytest.raises(RuntimeError, match="start"):
        prop.step(_image())
    with pytest.raises(TypeError, match="mask.*bool"):
        prop.start(_image(), _square_mask().astype(np.uint8))
    with pytest.raises(ValueError, match="mask.*shape"):
        prop.start(_image(), np.zeros((H, W + 1), dtype=bool))
    with pytest.raises(TypeError, match="image.*uint8"):
        prop.start(_image().astype(np.float64), _square_mask())
    prop.start(_image(), _square_mask())
    with pytest.raises(ValueError, match="image.*frame size"):
        prop.step(np.zeros((H + 2, W, 3), dtype=np.uint8))
    with pytest.raises(FileNotFoundError, match="checkpoint"):
        Sam2Propagator("/nonexistent/sam2.1_hiera_tiny.pt")


# ---- the timing bench (offroad bench segment --sam2) ----------------------------------------


def test_bench_times_the_generator_per_point_and_batched_prompting_on_one_frame(image_model):
    # Four prompts (a 2 x 2 grid) on a 128 x 96 frame keep it to seconds; the counts are the
    # point: one encoder pass for the generator, per-point (encoded once) and batched
    # prompting, one per point when re-encoded; one decoder call for the generator and the
    # batched method, one per point otherwise.
    from offroad.bench import sam2_segment as bench

    calls = count_encoder(image_model)
    methods = list(bench.METHODS)
    assert methods == ["amg", "per-point", "per-point-reencoded", "batched"]
    rows = bench.run(image_model, [_image()], points_per_side=2, warmup=False)
    assert [r.method for r in rows] == methods
    by = {r.method: r for r in rows}
    for r in rows:
        assert len(r.seconds) == len(r.post_seconds) == 1
        assert r.seconds[0] > 0 and 0 <= r.post_seconds[0] < r.seconds[0] and r.mean > 0
        assert 0 <= r.masks[0] <= r.model_masks[0]
    passes = {m: (by[m].encoder_passes, by[m].decoder_passes) for m in methods}
    assert passes == {
        "amg": ([1], [1]),
        "per-point": ([1], [4]),
        "per-point-reencoded": ([4], [4]),
        "batched": ([1], [1]),
    }
    assert by["batched"].model_masks == by["per-point"].model_masks == [4]
    assert calls[0] == 7  # the bench's own counting agrees with the wrapped encoder
    # The hooks are gone afterwards: a plain segment is not counted by them any more.
    Sam2Segmenter(None, model=image_model).segment(_image(), prompt_grid(H, W, n=1))
    assert calls[0] == 8

    setup = bench.Setup("tiny", TINY, "random", "cpu", (W, H), 1, "1 test frame")
    t = bench.table(rows, setup)
    assert t.row_count == 4
    for words in ("model tiny", "random weights", "device cpu", f"{W} x {H} frames", "1 torch"):
        assert words in str(t.title)
    text = " ".join(bench.notes(rows, setup, points_per_side=2))
    assert "pred_iou_thresh 0.5" in text and "13 s" in text and "3.5 s" in text
    # Without the re-encoded method (the CLI's --no-reencoded): the other three rows.
    three = [r for r in rows if r.method != "per-point-reencoded"]
    assert bench.table(three, setup).row_count == 3


def test_bench_reencoding_changes_the_time_not_the_masks(image_model):
    from offroad.bench import sam2_segment as bench

    image, points = _image(), prompt_grid(H, W, n=2)[:2]
    predictor = Sam2Segmenter(None, model=image_model).predictor
    calls = count_encoder(image_model)
    once = bench._best_per_point(predictor, image, points, reencode=False)
    assert calls[0] == 1
    again = bench._best_per_point(predictor, image, points, reencode=True)
    assert calls[0] == 3
    assert once.shape == (2, H, W) and np.array_equal(once, again)


def test_bench_builds_random_weights_from_the_size_and_rejects_bad_arguments():
    from offroad.bench import sam2_segment as bench

    model, setup = bench.build_model("random", "tiny", "cpu")
    assert (setup.model, setup.config, setup.weights, setup.device) == (
        "tiny",
        TINY,
        "random",
        "cpu",
    )
    again, _ = bench.build_model("random", None, "cpu")  # tiny by default, seed 0: same weights
    a, b = model.state_dict(), again.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(ValueError, match="model: expected one of tiny"):
        bench.build_model("random", "huge", "cpu")
    with pytest.raises(ValueError, match="device"):
        bench.build_model("random", "tiny", "tpu")
    with pytest.raises(FileNotFoundError, match="checkpoint"):
        bench.build_model("/nonexistent/sam2.1_hiera_tiny.pt", None, "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="device.*no CUDA"):
            bench.build_model("random", "tiny", "cuda")
    with pytest.raises(ValueError, match="methods"):
        bench.run(model, [_image()], methods=["magic"])


def test_the_paper_report_times_sam2_per_frame(image_model):
    """Table 1 of `offroad paper` with SAM2: the generator, per-point and batched prompting,
    one figure per frame, named with the model, the weights and the device."""
    from offroad import paper
    from offroad.bench import sam2_segment as bench

    setup = bench.Setup("tiny", TINY, "random", "cpu", (W, H), 1, "")
    data: dict = {}
    rows = paper.sam2_rows(image_model, setup, [_image(), _image(1)], (W, H), data, 2)
    assert [r[0].split("), ")[1] for r in rows] == [
        "automatic mask generator",
        "per point, encoded once",
        "batched (ours)",
    ]
    assert all(r[0].startswith("ours: SAM2 tiny (random weights, cpu") for r in rows)
    assert all(len(r) == 3 and all(float(c) > 0 for c in r[1:]) for r in rows)
    assert set(data["sam2"]) == {"amg", "per-point", "batched"}
