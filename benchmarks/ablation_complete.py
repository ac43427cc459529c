"""The synthetic ablation, complete: the paper's five rows and the authors' network as a sixth,
3 seeds each, 4000 steps (``experiment=ablation_synthetic``), trained and then scored into the
files of docs/results/ablation_synthetic.

    export GLOBALDIFF_ROOT=ROOT      # a quickstart's root: its corpus and caches are reused
    python benchmarks/ablation_complete.py train a     # the two lanes side by side, in two shells;
    python benchmarks/ablation_complete.py train b     # each at 1 thread (--threads)
    python benchmarks/ablation_complete.py score --out OUT [--dry-run]

``train LANE`` runs the lane's sweeps (``LANES``), each in its own fixed sweep folder under
``ROOT/outputs/multirun`` with ``ckpt_path=last``: rerun the same command after a stop and it
resumes the killed job and skips the finished ones. Run both lanes on one commit (a resume must
not change the code mid-run); a git worktree of that commit with ``PYTHONPATH=<worktree>/src``
keeps main free to move.

``score`` works on the finished sweeps:
1. per-part FGD of every job at ``checkpoints/last.ckpt`` (``ablation_parts.py``: the body and hand
   evaluators; it also checks the job's own all-joint FGD), into ``OUT/parts/<sweep>``;
2. the table with intervals over seeds and Welch tests against the previous row and the best,
   and each step's change with its interval and Holm-adjusted p (``globaldiff-report OUT/parts
   --out OUT``: ``ablation.{md,csv,png}``, ``ablation_steps.csv``);
3. the validation curves of every job, all rows in one figure (``ablation_curves.py``:
   ``OUT/curves.{csv,png}``);
4. the position error by depth, and the error at each constraint level, of every checkpoint of
   every row (``globaldiff-analyze model-error-depth``, 64 test windows: ``OUT/depth/``);
5. Figure 6: every job generates the test recording ``2_bruno_0_5_5`` from its true seed frames
   (``globaldiff-generate``, ``OUT/fig6/``); ``globaldiff-analyze fingertip-trajectory`` draws
   seed 0 of each row (``OUT/fig6.png``) and writes every job's mean fingertip acceleration
   (``OUT/fig6_accelerations.csv``).

``--dry-run`` prints the commands without running them. Each command's own output goes to the
console; a failure stops the run with its exit status.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

from globaldiff.report import _row_order, collect_results, derive_label

# lane -> [(sweep folder, overrides)]: the jobs of one lane run one after another.
OFFICIAL_ROW = [
    "+ablation=global_lj_ls_lm", "model=official_small", "ablation.name=official_full",
    'ablation.label="authors network + L_j + L_s + L_m"', "ablation.order=5", "seed=0,1,2",
]  # fmt: skip
# Nine jobs a lane. The per-job times measured in this sweep (AMD EPYC, 1 thread a lane) put the
# local row, whose forward kinematics chains 55 rotation products, at about the cost of a row with
# L_j + L_s, so the two lanes take about the same time. Growing the full row's seed list from 0,1
# to 0,1,2 keeps its first jobs' numbers, so jobs trained under the shorter list resume as they are.
LANES: dict[str, list[tuple[str, list[str]]]] = {
    "a": [
        ("ablation31_a", ["+ablation=global_lj,global_lj_ls", "seed=0,1,2"]),
        ("ablation31_full", ["+ablation=global_lj_ls_lm", "seed=0,1,2"]),
    ],
    "b": [
        ("ablation31_official", OFFICIAL_ROW),
        ("ablation31_b", ["+ablation=local,global", "seed=0,1,2"]),
    ],
}
SWEEPS = [name for lane in LANES.values() for name, _ in lane]
FIGURE_RECORDING, FIGURE_SPEAKER = "2_bruno_0_5_5", 2
BENCHMARKS = Path(__file__).resolve().parent


def _root() -> Path:
    root = os.environ.get("GLOBALDIFF_ROOT")
    if not root:
        sys.exit("set GLOBALDIFF_ROOT to the root the sweeps train in (a quickstart's root)")
    return Path(root)


def _run(command: list[str], dry_run: bool, env: dict[str, str] | None = None) -> None:
    print("$ " + shlex.join(command), flush=True)
    if dry_run:
        return
    done = subprocess.run(command, env=env, check=False)
    if done.returncode:
        sys.exit(done.returncode)


def train(lane: str, threads: int, dry_run: bool) -> None:
    multirun = _root() / "outputs" / "multirun"
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    for name, overrides in LANES[lane]:
        command = ["globaldiff-train", "-m", "experiment=ablation_synthetic", *overrides]
        _run([*command, "ckpt_path=last", f"hydra.sweep.dir={multirun / name}"], dry_run, env)


def _slug(label: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", label.lower()).strip("_")


def _corpus(root: Path) -> Path:
    """The synthetic corpus's cache folder (its recordings and rest joints)."""
    found = sorted(p for p in (root / "data" / "cache" / "synthetic").glob("*") if p.is_dir())
    if len(found) != 1:
        sys.exit(f"expected one synthetic corpus under {root}/data/cache/synthetic, found {found}")
    return found[0]


def finished_jobs(multirun: Path) -> list[tuple[str, int, Path]]:
    """``(row label, seed, job folder)`` of every finished job of the sweeps, in the paper's row
    order, seeds ascending; a sweep with unfinished jobs stops the scoring with their folders."""
    jobs = []
    for name in SWEEPS:
        results, missing = collect_results(multirun / name)
        if missing:
            sys.exit(f"{name}: unfinished jobs {[str(m) for m in missing]}: train them first")
        jobs += [(derive_label(r), int(r["seed"]), Path(r["job_dir"])) for r in results]
    return sorted(jobs, key=lambda job: (_row_order(job[0]), job[1]))


def score(out: Path, dry_run: bool) -> None:
    root = _root()
    multirun = root / "outputs" / "multirun"
    python = sys.executable
    for name in SWEEPS:
        _run([python, str(BENCHMARKS / "ablation_parts.py"), str(multirun / name),
              "--checkpoint", "last", "--out", str(out / "parts" / name)], dry_run)  # fmt: skip
    _run(["globaldiff-report", str(out / "parts"), "--out", str(out)], dry_run)
    _run([python, str(BENCHMARKS / "ablation_curves.py"), *(str(multirun / n) for n in SWEEPS),
          "--out", str(out / "curves.csv"), "--plot", str(out / "curves.png")], dry_run)  # fmt: skip
    jobs = finished_jobs(multirun)
    depth = ["globaldiff-analyze", "model-error-depth"]
    for label, _, job in jobs:
        depth += ["--checkpoint", f"{label}={job / 'checkpoints' / 'last.ckpt'}"]
    _run([*depth, "--out", str(out / "depth"), "--windows", "64", f"paths.root_dir={root}"],
         dry_run)  # fmt: skip
    corpus = _corpus(root)
    truth = corpus / "smplxflame_30" / f"{FIGURE_RECORDING}.npz"
    figure = [f"ground truth={truth}"]
    every_seed = [f"ground truth={truth}"]
    for label, seed, job in jobs:
        generated = out / "fig6" / f"{_slug(label)}_seed{seed}"
        _run(["globaldiff-generate", f"ckpt_path={job / 'checkpoints' / 'last.ckpt'}",
              f"audio={corpus / 'wave16k' / f'{FIGURE_RECORDING}.wav'}",
              f"speaker={FIGURE_SPEAKER}", f"seed_npz={truth}",
              "render=false", "precision=32", f"out_dir={generated}"], dry_run)  # fmt: skip
        motion = generated / f"{FIGURE_RECORDING}.npz"
        every_seed.append(f"{label} seed {seed}={motion}")
        if seed == 0:
            figure.append(f"{label}={motion}")
    tip = ["globaldiff-analyze", "fingertip-trajectory",
           "--rest-joints", str(corpus / "rest_joint_position_by_speaker.npz"),
           "--speaker", str(FIGURE_SPEAKER), "--start", "8"]  # fmt: skip
    _run([*tip, *_motions(figure), "--out", str(out / "fig6.png")], dry_run)
    _run([*tip, *_motions(every_seed), "--csv", str(out / "fig6_accelerations.csv")], dry_run)


def _motions(labelled: list[str]) -> list[str]:
    return [word for motion in labelled for word in ("--motion", motion)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    train_parser = commands.add_parser("train", help="run one lane's sweeps")
    train_parser.add_argument("lane", choices=sorted(LANES))
    train_parser.add_argument("--threads", type=int, default=1)
    train_parser.add_argument("--dry-run", action="store_true")
    score_parser = commands.add_parser("score", help="the table and figures of finished sweeps")
    score_parser.add_argument("--out", type=Path, required=True)
    score_parser.add_argument("--dry-run", action="store_true")
    args = parser.parse_args(argv)
    if args.command == "train":
        train(args.lane, args.threads, args.dry_run)
    else:
        score(args.out, args.dry_run)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
