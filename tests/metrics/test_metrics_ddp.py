"""The metrics under 2-process CPU DDP (gloo): uneven shards give the single-process value.

Both ranks get different numbers of sequences / feature rows of the same data (rank 0 may even get
none for one metric); torchmetrics sums the states in ``compute()`` because a process group is
initialised, and every rank must then return the value one process gets on all the data. The
same holds for the intervals over 10 s blocks: their per-block states are gathered and sorted by
sequence key, so every rank gets the single process's interval, even a rank that saw nothing.
"""

from __future__ import annotations

import os
import socket
import warnings

import numpy as np
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from globaldiff.metrics import (
    BeatAlign,
    FaceErrors,
    FrechetGestureDistance,
    IntervalConfig,
    Jitter,
    L1Diversity,
)

WORLD_SIZE = 2
FPS = 30.0
# Sequence i goes to rank SHARDS[i]: 2 sequences on rank 0, 5 on rank 1.
SHARDS = (0, 1, 1, 0, 1, 1, 1)
FEATURE_DIM = 12


def make_data(seed: int = 0) -> dict:
    """The same sequences in every process (seeded)."""
    gen = torch.Generator().manual_seed(seed)
    rng = np.random.default_rng(seed)
    data = {"motion": [], "onsets": [], "face": [], "real": [], "fake": []}
    for i in range(len(SHARDS)):
        frames = 400 + 137 * i  # 1 to 3 blocks of 10 s
        pos = torch.cumsum(0.02 * torch.randn(frames, 55, 3, generator=gen, dtype=torch.float64), 0)
        data["motion"].append(pos)
        data["onsets"].append(np.sort(rng.uniform(0.0, frames / FPS, size=12)))
        data["face"].append(
            (torch.randn(frames, 100, generator=gen), torch.randn(frames, 100, generator=gen))
        )
        data["real"].append(torch.randn(5 + 3 * i, FEATURE_DIM, generator=gen))
        data["fake"].append(1.2 * torch.randn(4 + 2 * i, FEATURE_DIM, generator=gen) + 0.3)
    return data


def run_metrics(data: dict, indices, l1_indices=None) -> dict[str, float]:
    """Update the metrics with the sequences ``indices`` (keyed by their index, as the evaluation
    keys recordings) and compute them and their intervals (jackknife and BCa bootstrap)."""
    l1_indices = indices if l1_indices is None else l1_indices
    bc = BeatAlign(mean_speed=np.full(55, 0.5))
    l1 = L1Diversity()
    face = FaceErrors()
    jitter = Jitter()
    fgd = FrechetGestureDistance(FEATURE_DIM)
    for i in indices:
        frames = len(data["motion"][i])
        bc.update(data["motion"][i], onsets=data["onsets"][i], key=i)
        face.update(*data["face"][i], key=i)
        jitter.update(data["motion"][i], key=i)
        for name, real in (("real", True), ("fake", False)):
            rows = data[name][i]
            starts = np.linspace(0, frames - 1, len(rows)).astype(int)
            fgd.update(rows, real=real, key=i, frames=starts, num_frames=frames)
    for i in l1_indices:
        l1.update(data["motion"][i], key=i)
    out = {
        "bc": bc.compute().item(),
        "l1": l1.compute().item(),
        "jitter": jitter.compute().item(),
        "fgd": fgd.compute().item(),
        **{k: v.item() for k, v in face.compute().items()},
    }
    bca = IntervalConfig(method="bca", resamples=200)
    for name, metric in (("bc", bc), ("l1", l1), ("jitter", jitter), ("fgd", fgd)):
        out[f"{name}_ci"] = metric.interval()
        if name != "fgd":
            out[f"{name}_bca"] = metric.interval(bca)
    for name, ci in face.intervals().items():
        out[f"{name}_ci"] = ci
    return out


def _worker(rank: int, port: int, out_dir: str) -> None:
    torch.set_num_threads(1)
    os.environ["MASTER_ADDR"] = "127.0.0.1"
    os.environ["MASTER_PORT"] = str(port)
    dist.init_process_group("gloo", rank=rank, world_size=WORLD_SIZE)
    try:
        data = make_data()
        mine = [i for i, r in enumerate(SHARDS) if r == rank]
        # L1Diversity: rank 0 gets no sequence at all (its states stay zero).
        l1_mine = mine if rank == 1 else []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "compute before update" on the empty rank
            result = run_metrics(data, mine, l1_indices=l1_mine)
        torch.save(result, os.path.join(out_dir, f"rank{rank}.pt"))
    finally:
        dist.destroy_process_group()


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.fixture(scope="module")
def ddp_results(tmp_path_factory) -> list[dict[str, float]]:
    out_dir = tmp_path_factory.mktemp("ddp_metrics")
    mp.spawn(_worker, args=(_free_port(), str(out_dir)), nprocs=WORLD_SIZE, join=True)
    return [torch.load(out_dir / f"rank{r}.pt") for r in range(WORLD_SIZE)]


@pytest.fixture(scope="module")
def single_process() -> dict[str, float]:
    data = make_data()
    everything = list(range(len(SHARDS)))
    return run_metrics(data, everything, l1_indices=[i for i, r in enumerate(SHARDS) if r == 1])


@pytest.mark.parametrize("key", ["fgd", "bc", "l1", "face_mse", "face_lvd"])
def test_every_rank_gets_the_single_process_value(ddp_results, single_process, key):
    expected = single_process[key]
    assert np.isfinite(expected) and expected != 0
    for rank, result in enumerate(ddp_results):
        assert result[key] == pytest.approx(expected, rel=1e-6), f"rank {rank}"


@pytest.mark.parametrize(
    "key",
    ["fgd_ci", "bc_ci", "l1_ci", "jitter_ci", "face_mse_ci", "face_lvd_ci", "bc_bca", "l1_bca",
     "jitter_bca"],
)  # fmt: skip
def test_every_rank_gets_the_single_process_interval(ddp_results, single_process, key):
    expected = single_process[key]
    assert expected is not None and expected[0] < expected[1]
    value = single_process[key.split("_ci")[0].split("_bca")[0]]
    assert expected[0] <= value <= expected[1]
    for rank, result in enumerate(ddp_results):
        assert result[key] == pytest.approx(expected, rel=1e-9), f"rank {rank}"


def test_shards_are_uneven_and_cover_the_data():
    counts = [SHARDS.count(r) for r in range(WORLD_SIZE)]
    assert sorted(counts) == [2, 5]
    # A single rank alone gives a different value: the sync really matters.
    data = make_data()
    alone = run_metrics(data, [i for i, r in enumerate(SHARDS) if r == 0])
    full = run_metrics(data, list(range(len(SHARDS))))
    assert alone["fgd"] != pytest.approx(full["fgd"], rel=1e-3)
    assert alone["face_mse"] != pytest.approx(full["face_mse"], rel=1e-6)
