"""What ``globaldiff-train`` prints (issue 27): no third-party noise a user cannot act on, one
timed line per stage, and progress lines when the output is not a terminal. The stage helper, the
progress lines, the third-party filter and the CSV logger's check are tested on their own too."""

from __future__ import annotations

import itertools
import logging
import math
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path
from types import SimpleNamespace

import pytest

from globaldiff.lightning.progress import (
    LogLineProgress,
    TerminalProgressBar,
    console_progress,
    evaluation_line,
    training_line,
)
from globaldiff.utils.console import format_duration, quiet_third_party, stage

# Lines no run may print: each is a message the user cannot act on (issue 27).
NOISE = {
    "Lightning's litlogger tip": r"litlogger",
    "a third-party deprecation warning": r"is deprecated",
    "the CSV logger's warning on a fresh run directory": r"will be deleted",
    "torch.from_numpy on a read-only array": r"not writable",
    "Lightning's epoch count under max_epochs=-1": r"Epoch \d+/-2",
    "tqdm's warning of a bar past its total": r"clamping frac",
    "a line of Lightning's own log handler (printed beside Hydra's)": r"^INFO: ",
}
DONE = r"\.\.\. done in [\d.]+ s|\.\.\. done in \d+ min \d+ s"
STAGES = [
    "pretraining the VAE (once)",
    "  training the VAE",  # inside the pretraining stage: indented
    "pretraining the FGD evaluator (once)",
    "training the generator",
    "evaluating test",
    "rendering the clip",
]
# A few steps of each stage on a small synthetic corpus (2 speakers, 1.5 min) and narrow networks,
# the pretrained VAE and evaluator built (the shipped ones are for the default corpus).
TINY_MAIN_JOB = [
    "print_config=false",
    "data.synthetic.speakers=2",
    "data.synthetic.minutes=1.5",
    "data.synthetic.eval_minutes=0.5",
    "data.batch_size=8",
    "model.generator.width=32",
    "model.face.width=32",
    "model.vae.width=32",
    "model.evaluator.width=32",
    "pretrain.vae.max_epochs=1",  # an epoch of 11 steps, validated
    "+pretrain.vae.check_val_every_n_epoch=1",
    "pretrain.evaluator.max_steps=4",
    "trainer.max_epochs=-1",
    "trainer.max_steps=6",
    "trainer.val_check_interval=3",  # optimizer steps, not batches of an epoch
    "trainer.check_val_every_n_epoch=null",
    "+trainer.limit_val_batches=1",
    "task.evaluate_splits=[test]",
    "callbacks.progress.every_n_steps=2",
]


def test_the_main_job_prints_stages_and_progress_and_no_noise(tmp_path):
    env = {**os.environ, "GLOBALDIFF_ROOT": str(tmp_path), "WANDB_MODE": "offline"}
    env.pop("LOCAL_RANK", None)
    command = [sys.executable, "-m", "globaldiff.cli.train", *TINY_MAIN_JOB]
    done = subprocess.run(
        [*command, f"hydra.run.dir={tmp_path / 'run'}"], cwd=tmp_path, env=env,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=600,
    )  # fmt: skip
    output = done.stdout
    assert done.returncode == 0, output[-4000:]
    lines = output.splitlines()
    for what, pattern in NOISE.items():
        found = [line for line in lines if re.search(pattern, line)]
        assert not found, f"{what}: {found[:3]}"
    lightning = [
        m.group(1)
        for line in lines
        if (m := re.search(r"\]\[lightning[\w.]*\]\[INFO\] - (.*)", line))
    ]
    assert "Seed set to 0" in lightning  # Lightning's records reach Hydra's log format
    assert not [a for a, b in itertools.pairwise(lightning) if a == b], lightning
    for name in STAGES:
        start = f"stage: {re.escape(name)} ...$"
        assert any(re.search(start, line) for line in lines), name
        assert any(re.search(f"stage: {re.escape(name)} ({DONE})$", line) for line in lines), name
    progress = (
        r"step \d+/6 \(\d+%\), epoch 0, train/loss [-\d.e+]+, elapsed .+, [\d.]+ steps/s, ETA "
    )
    assert any(re.search(progress, line) for line in lines), output[-4000:]
    assert any(
        re.search(r"validation at step 3: val/loss [-\d.e+]+ \(took ", line) for line in lines
    )
    # Hydra's log file of the run holds the same lines
    assert (
        "stage: training the generator ... done in" in (tmp_path / "run" / "train.log").read_text()
    )


# --- the stage helper ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("seconds", "text"),
    [
        (4.23, "4.2 s"),
        (12.4, "12 s"),
        (92, "1 min 32 s"),
        (3599.6, "1 h 00 min"),
        (7530, "2 h 05 min"),
    ],
)
def test_durations_read_as_a_person_says_them(seconds, text):
    assert format_duration(seconds) == text


def _stage_messages(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == "globaldiff.utils.console"]


def test_stage_logs_its_start_and_its_time_and_indents_a_nested_stage(caplog, monkeypatch):
    clock = iter([0.0, 1.0, 3.5, 92.0])
    monkeypatch.setattr("globaldiff.utils.console.perf_counter", lambda: next(clock))
    with (
        caplog.at_level(logging.INFO, logger="globaldiff.utils.console"),
        stage("pretraining the VAE (once)"),
        stage("training the VAE"),
    ):
        pass
    assert _stage_messages(caplog) == [
        "stage: pretraining the VAE (once) ...",
        "stage:   training the VAE ...",
        "stage:   training the VAE ... done in 2.5 s",
        "stage: pretraining the VAE (once) ... done in 1 min 32 s",
    ]


def test_a_failed_stage_says_so_and_raises(caplog):
    with caplog.at_level(logging.INFO, logger="globaldiff.utils.console"):
        with pytest.raises(RuntimeError, match="boom"), stage("evaluating test"):
            raise RuntimeError("boom")
        with stage("rendering the clip"):  # the next stage is not indented
            pass
    messages = _stage_messages(caplog)
    assert re.fullmatch(r"stage: evaluating test \.\.\. failed after [\d.]+ s", messages[1])
    assert messages[2] == "stage: rendering the clip ..."


# --- the progress display -----------------------------------------------------------------------


def test_the_training_line_has_step_epoch_loss_elapsed_rate_and_eta():
    line = training_line(150, 1000, 3, {"train/loss": 0.51234}, elapsed=60.0, steps_done=150)
    assert line == (
        "step 150/1000 (15%), epoch 3, train/loss 0.5123, elapsed 1 min 0 s, 2.5 steps/s, "
        "ETA 5 min 40 s"
    )
    # a resumed run: the rate counts this process's steps alone
    assert training_line(600, 1000, 7, {}, 10.0, 100).endswith("10 steps/s, ETA 40 s")
    unbounded = training_line(10, math.inf, 0, {}, elapsed=5.0, steps_done=10)
    assert unbounded == "step 10, epoch 0, elapsed 5.0 s, 2 steps/s"
    assert training_line(0, 100, 0, {}, elapsed=0.0, steps_done=0) == (
        "step 0/100 (0%), epoch 0, elapsed 0.0 s"
    )


def test_the_evaluation_line_has_the_scores_and_the_time():
    line = evaluation_line("validation", 300, {"val/loss": 3.91412, "val/fgd": 1.4}, took=4.24)
    assert line == "validation at step 300: val/loss 3.914, val/fgd 1.4 (took 4.2 s)"
    assert evaluation_line("test", 8, {}, took=1.0) == "test at step 8: no metrics (took 1.0 s)"


@pytest.mark.parametrize(
    ("max_epochs", "text"), [(-1, "Epoch 138"), (None, "Epoch 138"), (5, "Epoch 3/4")]
)
def test_the_terminal_bar_counts_epochs_without_minus_two(max_epochs, text):
    bar = TerminalProgressBar()
    bar._trainer = SimpleNamespace(max_epochs=max_epochs)
    assert bar._get_train_description(138 if text.startswith("Epoch 138") else 3).rstrip() == text


def test_the_style_follows_the_terminal_unless_asked(monkeypatch):
    monkeypatch.setattr(sys, "stdout", SimpleNamespace(isatty=lambda: True))
    assert isinstance(console_progress(), TerminalProgressBar)
    monkeypatch.setattr(sys, "stdout", SimpleNamespace(isatty=lambda: False))
    lines = console_progress(every_n_steps=7, every_n_seconds=None)
    assert isinstance(lines, LogLineProgress) and (lines.every_n_steps, lines.every_n_seconds) == (
        7,
        0,
    )
    assert isinstance(console_progress("bar"), TerminalProgressBar)
    with pytest.raises(ValueError, match="auto, bar or lines"):
        console_progress("rich")


def test_the_line_progress_writes_every_n_steps_and_after_validation(caplog, tmp_path):
    import lightning as L
    from lightning.pytorch.demos.boring_classes import BoringModel

    class LoggingModel(BoringModel):
        def training_step(self, batch, batch_idx):
            out = super().training_step(batch, batch_idx)
            self.log("train/loss", out["loss"], prog_bar=True)
            return out

        def validation_step(self, batch, batch_idx):
            self.log("val/loss", self.step(batch), prog_bar=True)

    trainer = L.Trainer(
        max_steps=5, limit_train_batches=10, limit_val_batches=1, val_check_interval=4,
        callbacks=[LogLineProgress(every_n_steps=2, every_n_seconds=None)], logger=False,
        enable_checkpointing=False, enable_model_summary=False, default_root_dir=tmp_path,
        num_sanity_val_steps=1,
    )  # fmt: skip
    with caplog.at_level(logging.INFO, logger="globaldiff.lightning.progress"):
        trainer.fit(LoggingModel())
    messages = [r.getMessage() for r in caplog.records if r.name == "globaldiff.lightning.progress"]
    assert [m.split(" (")[0].split(":")[0] for m in messages] == [
        "step 2/5",
        "step 4/5",
        "validation at step 4",
        "step 5/5",
    ], messages  # fmt: skip  (no line for the sanity check)
    assert re.fullmatch(
        r"step 2/5 \(40%\), epoch 0, train/loss [-\d.e+]+, elapsed .+ s, [\d.]+ steps/s, ETA .+ s",
        messages[0],
    )
    assert re.fullmatch(r"validation at step 4: val/loss [-\d.e+]+ \(took .+ s\)", messages[2])


# --- the third-party filter ---------------------------------------------------------------------


def test_quiet_third_party_filters_by_message_and_origin(monkeypatch):
    for name in ("lightning", "lightning.pytorch", "lightning.fabric"):
        logger = logging.getLogger(name)  # restored after the test
        monkeypatch.setattr(logger, "handlers", list(logger.handlers))
        monkeypatch.setattr(logger, "propagate", logger.propagate)
    leafspec = "`isinstance(treespec, LeafSpec)` is deprecated, use ... instead."
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        quiet_third_party()
        for module in ("lightning.pytorch.utilities._pytree", "our.own.module"):
            warnings.warn_explicit(leafspec, FutureWarning, "_pytree.py", 21, module=module)
        warnings.warn_explicit(leafspec, UserWarning, "_pytree.py", 21,
                               module="lightning.pytorch.utilities._pytree")  # fmt: skip
    shown = [w.category for w in caught if "LeafSpec" in str(w.message)]
    assert shown == [FutureWarning, UserWarning]  # the other module's, and another category

    records: list[str] = []
    handler = logging.Handler()
    handler.emit = lambda record: records.append(record.getMessage())
    root = logging.getLogger()
    root.addHandler(handler)
    try:
        quiet_third_party()  # idempotent: a second call adds nothing
        rank_zero = logging.getLogger("lightning.pytorch.utilities.rank_zero")
        rank_zero.info("💡 Tip: For seamless cloud logging, try installing [litlogger](...)")
        rank_zero.info("GPU available: False, used: False")
        logging.getLogger("elsewhere").warning("💡 Tip: litlogger")  # not Lightning's
    finally:
        root.removeHandler(handler)
    assert records == ["GPU available: False, used: False", "💡 Tip: litlogger"]
    # Lightning's own console handlers are gone: its records print once, through the root's
    assert not [
        h for h in logging.getLogger("lightning").handlers if type(h) is logging.StreamHandler
    ]
    assert logging.getLogger("lightning.pytorch").propagate


# --- the CSV logger on a fresh run directory ----------------------------------------------------


def _log_one_row(run_dir: Path, loss: float) -> None:
    from globaldiff.tracking import CSVLogger

    logger = CSVLogger(save_dir=str(run_dir), name="", version="")
    logger.log_metrics({"train/loss": loss}, step=0)
    logger.save()


def test_a_fresh_run_directory_that_hydra_filled_is_no_reason_to_warn(tmp_path, caplog):
    (tmp_path / ".hydra").mkdir()
    (tmp_path / ".hydra" / "config.yaml").write_text("seed: 0\n")
    (tmp_path / "train.log").write_text("")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _log_one_row(tmp_path, 1.5)
    assert not caught and not caplog.records
    assert "1.5" in (tmp_path / "metrics.csv").read_text()


def test_a_fresh_run_keeps_the_previous_runs_metrics(tmp_path, caplog):
    _log_one_row(tmp_path, 1.5)
    _log_one_row(tmp_path, 2.5)
    with caplog.at_level(logging.WARNING, logger="globaldiff.tracking"):
        _log_one_row(tmp_path, 3.5)
    assert "3.5" in (tmp_path / "metrics.csv").read_text()
    assert "1.5" in (tmp_path / "metrics.1.csv").read_text()
    assert "2.5" in (tmp_path / "metrics.2.csv").read_text()
    assert "kept as metrics.2.csv" in caplog.text
