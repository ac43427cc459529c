"""Sequence-level evaluation end to end: evaluator training, globaldiff-eval in one and two
processes (identical numbers), the training callback, and checkpoint selection on val/fgd."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from globaldiff.cli.train import train

from .configs import FAST, compose_config

EVAL_KEYS = {
    "fgd",
    "beat_align",
    "diversity",
    "jitter",
    "fingertip_jitter",
    "face_mse",
    "face_lvd",
    "gt_beat_align",
    "gt_diversity",
    "gt_jitter",
    "gt_fingertip_jitter",
    "num_sequences",
    "num_frames",
    "fgd_rows",
    "protocol",
    "interval",
    "mean_speed",
}


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval")
    evaluator = train(compose_config(root / "evaluator", ["task=evaluator", *FAST]))
    generator = train(
        compose_config(root / "generator", ["task=generator", "loss.latent=0", *FAST])
    )
    return {"root": root, "evaluator": evaluator["last_ckpt"], "generator": generator["last_ckpt"]}


def _eval_config(tmp_path, checkpoints, extra=()):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import open_dict

    from globaldiff.cli.train import CONFIG_DIR

    GlobalHydra.instance().clear()
    overrides = [
        f"ckpt_path={checkpoints['generator']}",
        f"evaluator_ckpt_path={checkpoints['evaluator']}",
        "steps=2",
        "trainer.enable_progress_bar=false",
        "data.synthetic.eval_minutes=1.0",  # the corpus of FAST
        *extra,
    ]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("eval", overrides=overrides, return_hydra_config=True)
        HydraConfig.instance().set_config(cfg)
    with open_dict(cfg):
        cfg.run_dir = str(tmp_path / "run")
        cfg.paths.root_dir = str(tmp_path)
        cfg.paths.cache_dir = str(checkpoints["root"].parent / "shared-cache")
        del cfg.hydra
    return cfg


def test_evaluate_writes_every_metric(tmp_path, checkpoints, capsys):
    from globaldiff.cli.eval import evaluate

    results = evaluate(_eval_config(tmp_path, checkpoints))
    written = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert set(written) >= EVAL_KEYS
    assert written["num_sequences"] == 4 and written["num_frames"] > 1000
    # what measured it: the machine and the code (this checkout's commit)
    assert written["machine"]["cpu"] and written["machine"]["torch_threads"] >= 1
    assert set(written["code"]) == {"globaldiff", "git_commit", "git_dirty"}
    assert results["fgd"] == written["fgd"] and written["fgd"] >= 0
    assert 0 <= written["beat_align"] <= 1 and 0 <= written["gt_beat_align"] <= 1
    assert written["mean_pose_diversity"] == pytest.approx(
        0, abs=1e-5
    )  # a still pose has no diversity
    assert (
        written["gt_fgd"] < written["mean_pose_fgd"]
    )  # ground truth is closer to itself than a still pose
    assert "mean pose" in capsys.readouterr().out
    # Every metric of every source carries its 95% interval over 10 s blocks.
    for key in ("fgd", "beat_align", "diversity", "jitter", "gt_jitter", "face_mse"):
        lo, hi = written[f"{key}_ci"]
        assert lo <= written[key] <= hi, key
    assert written["protocol"] == "beat2" and written["mean_speed"] == "training split"
    # One FGD row per 16 frames of each sequence (each drops its last T % 16 frames).
    rows, frames, sequences = written["fgd_rows"], written["num_frames"], written["num_sequences"]
    assert frames // 16 - sequences <= rows <= frames // 16
    assert written["interval"]["blocks"] >= written["num_sequences"]
    # the sampler it ran with (the checkpoint's: the official one) and its fixed precision
    assert written["precision"] == "32"
    assert written["sampling"]["smoothing_window"] == 7 and written["sampling"]["join"] == "average"
    assert written["sampling"]["solver"] == "reinterpolate"


def test_evaluate_samples_with_other_settings_on_request(tmp_path, checkpoints):
    from globaldiff.cli.eval import evaluate

    extra = ["sampling.smoothing_window=0", "sampling.solver=midpoint", "sampling.join=crossfade"]
    plain = evaluate(_eval_config(tmp_path / "plain", checkpoints, extra))
    official = evaluate(_eval_config(tmp_path / "official", checkpoints))
    written = json.loads((tmp_path / "plain" / "run" / "metrics.json").read_text())
    assert (written["sampling"]["smoothing_window"], written["sampling"]["solver"]) == (
        0,
        "midpoint",
    )
    assert official["jitter"] < plain["jitter"]  # the window filter smooths the motion


def _write_predictions(
    folder: Path, recordings, names: str = "{}", noise: float = 0.0, frames=None
):
    """The split's true motion as BEAT2 npz files (optionally with rotation noise; ``frames``:
    a function of a recording's length giving how many frames to write)."""
    import numpy as np
    import torch

    from globaldiff.representation import MotionRepresentation

    folder.mkdir(parents=True, exist_ok=True)
    gen = torch.Generator().manual_seed(0)
    for recording in recordings:
        kept = len(recording["motion"]) if frames is None else frames(len(recording["motion"]))
        motion = recording["motion"][:kept].double()
        poses, trans = MotionRepresentation("global").to_axis_angle(motion)
        poses = poses + noise * torch.randn(poses.shape, generator=gen, dtype=poses.dtype)
        np.savez(
            folder / (names.format(recording["id"]) + ".npz"), poses=poses.numpy().astype(
                np.float32), trans=trans.numpy(),
            expressions=recording["expressions"][:kept].numpy(), mocap_frame_rate=np.array(30),
        )  # fmt: skip


@pytest.fixture(scope="module")
def val_recordings(checkpoints):
    from hydra.utils import instantiate

    cfg = compose_config(checkpoints["root"] / "data", [*FAST])
    data = instantiate(cfg.data, representation="global", audio=instantiate(cfg.audio))
    data.setup("test")
    return data.recordings("val")


def test_motion_files_of_any_method_are_scored(tmp_path, checkpoints, val_recordings):
    """pred_dir mode: the split's own motion scores like its ground truth; noise scores worse;
    the official script's res_ prefix and EMAGE's _output suffix are accepted."""
    from globaldiff.cli.eval import evaluate

    _write_predictions(tmp_path / "same", val_recordings, names="res_{}")
    _write_predictions(tmp_path / "noisy", val_recordings, names="{}_output", noise=0.05)
    scored = {}
    for name in ("same", "noisy"):
        cfg = _eval_config(tmp_path / name, checkpoints)
        cfg.ckpt_path, cfg.pred_dir = None, str(tmp_path / name)
        scored[name] = evaluate(cfg)
        assert (tmp_path / name / "run" / "metrics.json").is_file()
    same, noisy = scored["same"], scored["noisy"]
    assert same["num_sequences"] == len(val_recordings)
    assert same["frames_scored"] == {r["id"]: len(r["motion"]) for r in val_recordings}
    assert same["beat_align"] == pytest.approx(same["gt_beat_align"], abs=1e-6)
    assert same["diversity"] == pytest.approx(same["gt_diversity"], rel=1e-5)
    assert same["fgd"] == pytest.approx(0.0, abs=1e-3)
    assert noisy["fgd"] > same["fgd"] + 1e-3 and noisy["jitter"] > 2 * same["jitter"]
    assert set(same) >= EVAL_KEYS - {"ckpt_path"}


def _official_length(frames: int, window: int = 60, seed: int = 8) -> int:
    """What the official test script writes for a recording of ``frames``: its first window, then
    ``window - seed`` new frames per window, ``60 + 52 (n - 1)``, as many windows as fit."""
    windows = 1 + (frames - window) // (window - seed)
    return window + (window - seed) * (windows - 1)


def test_the_authors_outputs_are_scored_on_speaker_2(tmp_path, checkpoints):
    """best_pid_2 (docs/official-release.md), on a synthetic stand-in: res_<id>.npz of speaker 2's
    test recordings at the official script's length, scored by globaldiff-eval pred_dir= on the
    common prefix of each recording."""
    from hydra.utils import instantiate

    from globaldiff.cli.eval import evaluate

    cfg = compose_config(checkpoints["root"] / "data", [*FAST, "data.speakers=[2]"])
    data = instantiate(cfg.data, representation="global", audio=instantiate(cfg.audio))
    data.setup("test")
    recordings = data.recordings("test")
    assert recordings and {int(r["id"].split("_")[0]) for r in recordings} == {2}
    _write_predictions(tmp_path / "best_pid_2", recordings, names="res_{}", frames=_official_length)
    cfg = _eval_config(tmp_path, checkpoints, ["split=test", "data.speakers=[2]"])
    cfg.ckpt_path, cfg.pred_dir = None, str(tmp_path / "best_pid_2")
    scored = evaluate(cfg)
    lengths = {r["id"]: _official_length(len(r["motion"])) for r in recordings}
    assert scored["frames_scored"] == lengths
    assert all(len(r["motion"]) - 52 < lengths[r["id"]] <= len(r["motion"]) for r in recordings)
    assert scored["num_sequences"] == len(recordings)
    assert scored["fgd"] == pytest.approx(0.0, abs=1e-3)  # their motion is the truth here


def test_a_checkpoint_of_the_official_script_is_scored_on_the_same_ruler(tmp_path, checkpoints):
    """``globaldiff-eval ckpt_path=<epoch_N of the official script>`` samples it with the official
    sampler and scores it with the same evaluator as a project checkpoint; audio features of
    another width than it was trained on are refused before any data is read."""
    from globaldiff.cli.eval import evaluate

    from .official_files import write_official_checkpoint, write_official_clone

    clone = write_official_clone(tmp_path / "GlobalDiff", face={})
    cfg = _eval_config(tmp_path, checkpoints, ["max_sequences=2"])
    cfg.ckpt_path = str(write_official_checkpoint(clone))
    results = evaluate(cfg)
    assert results["fgd"] > 0 and results["num_sequences"] == 2
    assert results["evaluator"] == str(checkpoints["evaluator"])
    assert results["sampling"]["solver"] == "reinterpolate" and not results["sampling"]["use_ema"]
    wide = write_official_clone(tmp_path / "GlobalDiff-wavlm", audio_dim=1024, face={})
    cfg.ckpt_path = str(write_official_checkpoint(wide, audio_dim=1024, epoch=39))
    with pytest.raises(
        ValueError,
        match=r"epoch_39 was trained on 1024-d audio features \(WavLM-large for the official "
        r"releases\), but audio=LibrosaFeatures gives 67",
    ):
        evaluate(cfg)


def test_motion_files_without_an_evaluator_still_get_every_other_metric(
    tmp_path, checkpoints, val_recordings, caplog
):
    from globaldiff.cli.eval import evaluate

    _write_predictions(tmp_path / "pred", val_recordings)
    (tmp_path / "pred" / "notes.npz").write_bytes(b"")  # matches no recording: ignored, named
    cfg = _eval_config(tmp_path, checkpoints, ["evaluator_ckpt_path=null"])
    cfg.ckpt_path, cfg.pred_dir = None, str(tmp_path / "pred")
    results = evaluate(cfg)
    assert results["fgd"] is None and results["fgd_ci"] is None
    assert results["ignored_files"] == ["notes.npz"]
    assert 0 < results["beat_align"] <= 1 and results["diversity"] > 0
    assert "FGD is null" in caplog.text and "notes.npz" in caplog.text


@pytest.mark.slow  # two evaluation processes, ~40 s (ranks' metric states: tests/metrics/test_metrics_ddp.py)
def test_two_processes_give_the_same_numbers_as_one(tmp_path, checkpoints):
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("LOCAL_RANK", "NODE_RANK", "WORLD_SIZE", "MASTER_ADDR", "MASTER_PORT")
    }
    env["GLOBALDIFF_ROOT"] = str(tmp_path)
    common = [
        f"ckpt_path={checkpoints['generator']}",
        f"evaluator_ckpt_path={checkpoints['evaluator']}",
        "steps=2",
        "max_sequences=3",
        "data.synthetic.eval_minutes=1.0",
        f"paths.cache_dir={checkpoints['root'].parent / 'shared-cache'}",
        "trainer.enable_progress_bar=false",
    ]
    runs = {}
    for name, trainer in (("one", "cpu"), ("two", "ddp_sim")):
        out = tmp_path / name
        result = subprocess.run(
            [sys.executable, "-m", "globaldiff.cli.eval", *common, f"trainer={trainer}", f"hydra.run.dir={out}"],
            capture_output=True, text=True, env=env, timeout=600, cwd=tmp_path,
        )  # fmt: skip
        assert result.returncode == 0, result.stderr[-3000:]
        runs[name] = json.loads((out / "metrics.json").read_text())
    assert runs["one"]["num_sequences"] == runs["two"]["num_sequences"] == 3  # 2 + 1: uneven shards
    for key, value in runs["one"].items():  # every number, interval and setting
        other = runs["two"][key]
        if (isinstance(value, float | int) and not isinstance(value, bool)) or isinstance(
            value, list
        ):
            assert other == pytest.approx(value, rel=1e-6, abs=1e-9), key
        else:
            assert other == value, key


def test_callback_logs_metrics_and_selects_on_val_fgd(tmp_path, checkpoints):
    cfg = compose_config(
        tmp_path,
        [
            "task=generator",
            "loss.latent=0",
            "callbacks=evaluation",
            f"evaluator_ckpt_path={checkpoints['evaluator']}",
            "callbacks.evaluation.every_n_epochs=1",
            "callbacks.evaluation.max_sequences=2",
            "callbacks.evaluation.steps=1",
            *FAST,
        ],
    )
    result = train(cfg)
    assert {
        "val/fgd",
        "val/beat_align",
        "val/diversity",
        "val/gt_beat_align",
        "val/face_mse",
    } <= set(result["metrics"])
    assert (
        Path(result["best_ckpt"]).name.startswith("best-fgd")
        and Path(result["last_ckpt"]).name == "last.ckpt"
    )


def test_test_split_once_at_the_end(tmp_path, checkpoints):
    cfg = compose_config(
        tmp_path,
        [
            "task=generator",
            "loss.latent=0",
            "callbacks=evaluation",
            f"evaluator_ckpt_path={checkpoints['evaluator']}",
            "callbacks.evaluation.every_n_epochs=100",
            "callbacks.evaluation.max_sequences=1",
            "callbacks.evaluation.steps=1",
            "test=true",
            *FAST,
        ],
    )
    metrics = train(cfg)["metrics"]
    assert "val/fgd" not in metrics  # every_n_epochs not reached: no crash, no FGD checkpoint yet
    assert {"test/fgd", "test/beat_align", "test/loss"} <= set(metrics)


def test_missing_evaluator_is_a_clear_error(tmp_path):
    from globaldiff.lightning.evaluation import EvaluationCallback

    with pytest.raises(FileNotFoundError, match="task=evaluator"):
        EvaluationCallback(evaluator_ckpt_path=str(tmp_path / "none.ckpt"))


def test_files_mode_finds_the_same_cached_evaluator_as_training(tmp_path, val_recordings):
    """``globaldiff-eval pred_dir=... evaluator_ckpt_path=auto`` (a real command line) builds or
    finds the corpus's cached evaluator under the same key ``globaldiff-train`` uses."""
    from globaldiff.pretrained import pretrained_checkpoint

    _write_predictions(tmp_path / "pred", val_recordings)
    cache = tmp_path / "cache"
    common = ["pretrain.evaluator.max_steps=4", "data.synthetic.eval_minutes=1.0",
              f"paths.cache_dir={cache}"]  # fmt: skip
    env = {k: v for k, v in os.environ.items() if k not in ("LOCAL_RANK", "WORLD_SIZE")}
    env["GLOBALDIFF_ROOT"] = str(tmp_path)
    done = subprocess.run(
        [sys.executable, "-m", "globaldiff.cli.eval", f"pred_dir={tmp_path / 'pred'}",
         "evaluator_ckpt_path=auto", "split=val", f"hydra.run.dir={tmp_path / 'run'}", *common],
        capture_output=True, text=True, env=env, timeout=600, cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    written = json.loads((tmp_path / "run" / "metrics.json").read_text())
    train_cfg = compose_config(tmp_path / "train", [*common])
    train_cfg.paths.cache_dir = str(cache)
    assert written["evaluator"] == str(pretrained_checkpoint(train_cfg, "evaluator"))
    assert written["fgd"] == pytest.approx(0.0, abs=1e-3) and written["fgd_rows"] > 0


# --------------------------------------------------------------------------- per-part FGD
def test_default_evaluator_key_is_that_of_every_cached_evaluator():
    """Part evaluators add a key of their own; the main evaluator's key (and so the cache every
    published figure was scored with) stays the one it always was."""
    import hashlib

    from globaldiff.cli.train import load_config
    from globaldiff.pretrained import pretrained_key

    cfg = load_config(["experiment=quickstart"])
    key = pretrained_key(cfg, "evaluator")
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:12]
    assert "part" not in key and digest == "78f4b8de60e4"
    assert pretrained_key(cfg, "evaluator", "all") == key
    assert pretrained_key(cfg, "evaluator", "hands") == {**key, "part": "hands"}
    with pytest.raises(ValueError, match="only the evaluator"):
        pretrained_key(cfg, "vae", "hands")


def test_part_evaluator_reads_only_its_joints():
    import torch

    from globaldiff.lightning.evaluator_module import EvaluatorModule, evaluator_input_dim
    from globaldiff.models.evaluator import MotionAutoencoder

    assert (evaluator_input_dim("all"), evaluator_input_dim("body")) == (330, 150)
    assert evaluator_input_dim("hands") == 180
    hands = EvaluatorModule(MotionAutoencoder(input_dim=180, width=16, feature_dim=4), part="hands")
    rot6d = torch.arange(330.0).expand(2, 330)
    assert torch.equal(hands.part_rot6d(rot6d), rot6d[:, 150:])
    assert hands.hparams.part == "hands"
    main = EvaluatorModule(MotionAutoencoder(width=16, feature_dim=4))
    assert "part" not in main.hparams and main.part == "all"  # as every old checkpoint
    with pytest.raises(ValueError, match="reads 25 joints"):
        EvaluatorModule(MotionAutoencoder(width=16, feature_dim=4), part="body")
    with pytest.raises(ValueError, match="one of"):
        EvaluatorModule(MotionAutoencoder(width=16, feature_dim=4), part="feet")


def test_part_fgd_says_where_motion_differs(tmp_path, checkpoints, val_recordings):
    """metrics.part_evaluators={body: auto, hands: auto}: both part evaluators are trained once
    into the cache (keyed like the main one, plus the part) and give fgd_body / fgd_hands for
    every source. Noise on the fingers only moves the hands' FGD; the body's stays that of the
    true motion, and the main FGD is unchanged by the option."""
    import numpy as np
    from omegaconf import open_dict

    from globaldiff.cli.eval import evaluate, results_markdown

    pred = tmp_path / "pred"
    _write_predictions(pred, val_recordings)
    for path in pred.glob("*.npz"):  # noise on the 30 finger joints only (axis-angle 75:165)
        data = dict(np.load(path))
        noise = np.random.default_rng(0).normal(0.0, 0.3, data["poses"][:, 75:].shape)
        data["poses"][:, 75:] += noise
        np.savez(path, **data)
    scores = {}
    for name, parts in (("main", {}), ("parts", {"body": "auto", "hands": "auto"})):
        cfg = _eval_config(tmp_path / name, checkpoints, ["pretrain.evaluator.max_steps=4"])
        with open_dict(cfg):
            cfg.ckpt_path, cfg.pred_dir, cfg.split = None, str(pred), "val"
            cfg.metrics.part_evaluators = parts
        scores[name] = evaluate(cfg)
    written = json.loads((tmp_path / "parts" / "run" / "metrics.json").read_text())
    assert written["fgd"] == pytest.approx(scores["main"]["fgd"], rel=1e-9)
    assert "fgd_body" not in scores["main"]
    assert written["fgd_body"] == pytest.approx(0.0, abs=1e-3)  # the body is the true body
    assert written["fgd_hands"] > 100 * max(written["fgd_body"], 1e-6)
    for key in ("fgd_hands", "gt_fgd_body", "gt_fgd_hands"):
        lo, hi = written[f"{key}_ci"]
        assert lo <= written[key] <= hi, key
    assert max(abs(v) for v in written["fgd_body_ci"]) < 1e-6  # 0 up to rounding
    cache = Path(written["part_evaluators"]["hands"]).parents[1]
    assert cache.name.startswith("evaluator_hands-")
    key = json.loads((cache / "key.json").read_text())
    assert key["part"] == "hands" and key["task"] == "evaluator"
    assert Path(written["part_evaluators"]["body"]).parents[1].name.startswith("evaluator_body-")
    table = results_markdown(written)
    assert "FGD hands" in table and "FGD hands" not in results_markdown(scores["main"])


def test_part_evaluator_of_another_part_is_refused(checkpoints):
    from globaldiff.evaluation import MetricSettings

    with pytest.raises(ValueError, match="'all' joints"):
        MetricSettings(part_evaluators={"hands": str(checkpoints["evaluator"])}).build(
            mean_speed=__import__("numpy").ones(55)
        )
    with pytest.raises(ValueError, match="resolved by globaldiff-train"):
        MetricSettings(part_evaluators={"hands": "auto"})


def test_one_scorer_gives_every_entry_point_the_same_numbers(tmp_path, checkpoints):
    """globaldiff-eval (a Trainer over EvaluationRun) and the evaluation after training (one
    process) go through the same GeneratorScorer: the same numbers on the same split and seed,
    and scoring again with the reused, reset metrics changes nothing."""
    from hydra.utils import instantiate

    from globaldiff.cli.eval import evaluate
    from globaldiff.evaluation import MetricSettings
    from globaldiff.lightning import GlobalDiffModule
    from globaldiff.lightning.evaluation import GeneratorScorer, load_evaluator

    cfg = _eval_config(tmp_path, checkpoints, ["split=val", "seed=3"])
    by_cli = evaluate(cfg)
    generator = GlobalDiffModule.load_for_sampling(checkpoints["generator"], map_location="cpu")
    data = instantiate(cfg.data, representation="global", audio=instantiate(cfg.audio))
    data.setup("test")
    scorer = GeneratorScorer.for_data(
        load_evaluator(checkpoints["evaluator"]), MetricSettings.from_config(cfg.metrics), data,
        generator.representation,
    )  # fmt: skip
    first = scorer.score(generator, data.recordings("val"), seed=3, steps=2)
    again = scorer.score(generator, data.recordings("val"), seed=3, steps=2)
    for key in ("fgd", "beat_align", "diversity", "jitter", "face_mse", "gt_fgd", "mean_pose_fgd"):
        assert first[key] == pytest.approx(by_cli[key], rel=1e-6), key
        assert again[key] == first[key], key
        assert again[f"{key}_ci"] == first[f"{key}_ci"], key
    assert scorer.provenance()["mean_speed"] == by_cli["mean_speed"] == "training split"


# --------------------------------------------------------------------------- EMAGE's evaluator
@pytest.fixture(scope="module")
def emage_file(tmp_path_factory):
    from .metrics.emage_weights import write_seeded_file

    path = tmp_path_factory.mktemp("emage") / "AESKConv_240_100.bin"
    write_seeded_file(path)
    return path


@pytest.mark.parametrize("protocol", ["emage", "official_fid"])
def test_emage_evaluator_scores_motion_files_and_says_so(
    tmp_path, checkpoints, val_recordings, emage_file, protocol
):
    """globaldiff-eval pred_dir=... metrics.fgd_evaluator=emage: FGD on EMAGE's network by the
    chosen protocol, no project evaluator needed; metrics.json and the table name the evaluator,
    the protocol and the file's digest."""
    from globaldiff.cli.eval import evaluate
    from globaldiff.report import results_markdown
    from globaldiff.utils.io import file_sha256

    _write_predictions(tmp_path / "same", val_recordings)
    _write_predictions(tmp_path / "noisy", val_recordings, noise=0.05)
    extra = ["metrics.fgd_evaluator=emage", f"metrics.emage_evaluator_path={emage_file}",
             f"metrics.fgd_protocol={protocol}", "evaluator_ckpt_path=null"]  # fmt: skip
    scored = {}
    for name in ("same", "noisy"):
        cfg = _eval_config(tmp_path / name, checkpoints, extra)
        cfg.ckpt_path, cfg.pred_dir = None, str(tmp_path / name)
        scored[name] = evaluate(cfg)
    same, noisy = scored["same"], scored["noisy"]
    ruler = {"evaluator": "emage", "protocol": protocol, "path": str(emage_file),
             "sha256": file_sha256(emage_file)}  # fmt: skip
    assert same["fgd_evaluator"] == ruler
    # A set against itself: emage_evaltools adds eps = 1e-6 inside the root only, so its floor is
    # -2 * 240 * eps (the reference's own value); the official script adds no eps.
    floor = -2 * 240 * 1e-6 if protocol == "emage" else 0.0
    assert same["fgd"] == pytest.approx(floor, abs=2e-5) and noisy["fgd"] > 100 * abs(floor)
    assert noisy["gt_fgd"] is not None and noisy["mean_pose_fgd"] is not None
    written = json.loads((tmp_path / "noisy" / "run" / "metrics.json").read_text())
    assert written["fgd_evaluator"]["protocol"] == protocol
    assert f"EMAGE AESKConv_240_100 ({protocol} protocol" in results_markdown(noisy)


def test_emage_evaluator_serves_the_generator_and_the_callback(tmp_path, checkpoints, emage_file):
    """The same file scores a generator in globaldiff-eval and in the training callback (one
    GeneratorScorer), with the same numbers."""
    from hydra.utils import instantiate

    from globaldiff.cli.eval import evaluate
    from globaldiff.lightning import GlobalDiffModule
    from globaldiff.lightning.evaluation import EvaluationCallback

    metrics = ["metrics.fgd_evaluator=emage", f"metrics.emage_evaluator_path={emage_file}"]
    cfg = _eval_config(tmp_path, checkpoints, ["split=val", "seed=0", *metrics])
    by_cli = evaluate(cfg)
    assert by_cli["fgd_evaluator"]["evaluator"] == "emage" and by_cli["fgd"] > 0
    callback = EvaluationCallback(None, metrics=cfg.metrics, steps=2)
    generator = GlobalDiffModule.load_for_sampling(checkpoints["generator"], map_location="cpu")
    data = instantiate(cfg.data, representation="global", audio=instantiate(cfg.audio))
    data.setup("test")
    logged = {}
    generator.log = lambda key, value, **_: logged.__setitem__(key, value)
    trainer = type("T", (), {"datamodule": data, "global_rank": 0, "world_size": 1})()
    callback.steps = 2
    callback._run(trainer, generator, "val")
    assert logged["val/fgd"] == pytest.approx(by_cli["fgd"], rel=1e-6)


def test_emage_without_a_file_is_one_line_and_no_traceback(tmp_path, checkpoints, val_recordings):
    """A real command line: a missing file gives one error line naming it and where it ships."""
    _write_predictions(tmp_path / "pred", val_recordings)
    missing = tmp_path / "AESKConv_240_100.bin"
    done = subprocess.run(
        [sys.executable, "-m", "globaldiff.cli.eval", f"pred_dir={tmp_path / 'pred'}", "split=val",
         "metrics.fgd_evaluator=emage", f"metrics.emage_evaluator_path={missing}",
         "data.synthetic.eval_minutes=1.0", f"paths.root_dir={tmp_path}",
         f"paths.cache_dir={checkpoints['root'].parent / 'shared-cache'}", "print_config=false",
         f"hydra.run.dir={tmp_path / 'run'}"],
        capture_output=True, text=True, timeout=600, env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )  # fmt: skip
    assert done.returncode == 2, done.stderr[-2000:]
    output = done.stdout + done.stderr
    assert "Traceback" not in output
    errors = [line for line in output.splitlines() if "EMAGE evaluator not found" in line]
    assert len(errors) == 1 and str(missing) in errors[0] and "Scripts/FM/EMAGE_VAE" in errors[0]


def test_emage_evaluator_serves_the_evaluation_after_training(tmp_path, checkpoints, emage_file):
    """The evaluation after training (results.json / results.md) with EMAGE's file and no project
    evaluator at all: the same numbers as globaldiff-eval, and both files name the ruler."""
    from hydra.utils import instantiate
    from omegaconf import open_dict

    from globaldiff.cli.eval import evaluate
    from globaldiff.lightning import GlobalDiffModule
    from globaldiff.training import _evaluate_after_training

    metrics = ["metrics.fgd_evaluator=emage", f"metrics.emage_evaluator_path={emage_file}"]
    by_cli = evaluate(_eval_config(tmp_path / "cli", checkpoints, ["split=val", *metrics]))
    cfg = compose_config(tmp_path / "train", ["task=quickstart", "evaluator_ckpt_path=null",
                                              *metrics, *FAST])  # fmt: skip
    with open_dict(cfg):
        cfg.task.evaluate_splits = ["val"]
        cfg.paths.cache_dir = str(checkpoints["root"].parent / "shared-cache")
    generator = GlobalDiffModule.load_for_sampling(checkpoints["generator"], map_location="cpu")
    data = instantiate(cfg.data, representation="global", audio=instantiate(cfg.audio))
    data.setup("test")
    run_dir = tmp_path / "train" / "run"
    run_dir.mkdir(parents=True, exist_ok=True)
    results = _evaluate_after_training(cfg, generator, data, run_dir, None)
    written = json.loads((run_dir / "results.json").read_text())
    assert written["fgd_evaluator"]["evaluator"] == "emage"
    assert written["splits"]["val"]["fgd_evaluator"]["protocol"] == "emage"
    assert "EMAGE AESKConv_240_100" in (run_dir / "results.md").read_text()
    assert results["val"]["gt_fgd"] == pytest.approx(by_cli["gt_fgd"], rel=1e-9)
