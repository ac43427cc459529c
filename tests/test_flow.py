"""Flow matching path and samplers; streaming generation returns exactly the audio's frames."""

from __future__ import annotations

import pytest
import torch

from globaldiff.flow import FlowMatching, overlap_windows, savgol_smooth, stream_windows


def test_path_endpoints_and_velocity():
    flow = FlowMatching()
    x0, x1 = torch.randn(3, 5, 7), torch.randn(3, 5, 7)
    torch.testing.assert_close(flow.interpolate(x0, x1, torch.zeros(3)), x0)
    torch.testing.assert_close(flow.interpolate(x0, x1, torch.ones(3)), x1 + 1e-3 * x0)
    t = torch.rand(3)
    x_t = flow.interpolate(x0, x1, t)
    # The path is straight: the velocity at x_t is x1 - (1 - sigma) x0 everywhere.
    torch.testing.assert_close(
        flow.velocity(x_t, x1, t), x1 - (1 - 1e-3) * x0, rtol=1e-4, atol=1e-4
    )


@pytest.mark.parametrize("solver", ["euler", "midpoint", "reinterpolate"])
def test_sampler_with_a_perfect_denoiser_recovers_the_data(solver):
    flow = FlowMatching(steps=5, solver=solver)
    x1 = torch.randn(2, 4, 6)
    calls = []

    def oracle(x_t, t):
        calls.append(float(t[0]))
        return x1

    sample = flow.sample(oracle, x1.shape, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(sample, x1, atol=1e-2, rtol=0)
    assert len(calls) == (5 if solver == "euler" else 10) and max(calls) < 1
    if solver == "reinterpolate":  # the official sampler: start and midpoint of 5 steps
        assert calls == pytest.approx([k / 10 for k in range(10)])
        torch.testing.assert_close(sample, x1, atol=0, rtol=0)  # the last prediction itself


def test_reinterpolation_does_not_amplify_independent_prediction_errors():
    """The ODE midpoint step's last update extrapolates between two predictions, about doubling
    their independent errors; the official sampler returns the last prediction, error 1x."""
    x1 = torch.zeros(2000, 1, 50)
    errors = {}
    for solver in FlowMatching.SOLVERS:
        noise = torch.Generator().manual_seed(0)
        sample = FlowMatching(solver=solver).sample(
            lambda x_t, t, noise=noise: x1 + 0.1 * torch.randn(x1.shape, generator=noise),
            x1.shape, generator=torch.Generator().manual_seed(1),
        )  # fmt: skip
        errors[solver] = float(sample.std() / 0.1)
    assert errors["reinterpolate"] == pytest.approx(1.0, abs=0.02)
    assert errors["midpoint"] > 2.0


def test_seed_blending_pulls_every_prediction_towards_the_seed():
    x1, seed = torch.zeros(2, 10, 3), torch.ones(2, 4, 3)
    seen = []

    def denoise(x_t, t):
        seen.append(x_t[:, :4].mean().item())
        return x1

    flow = FlowMatching(seed_blend=0.5)
    out = flow.sample(denoise, x1.shape, generator=torch.Generator().manual_seed(0), seed=seed)
    torch.testing.assert_close(out[:, :4], torch.full((2, 4, 3), 0.5))
    torch.testing.assert_close(out[:, 4:], x1[:, 4:])
    # the solver re-interpolated from the blended predictions, not from the raw ones
    assert seen[-1] > 0.2
    plain = FlowMatching(seed_blend=0.0).sample(
        denoise, x1.shape, generator=torch.Generator().manual_seed(0), seed=seed
    )
    torch.testing.assert_close(plain, x1)
    with pytest.raises(ValueError, match="seed_blend"):
        FlowMatching(seed_blend=1.5)


def test_savgol_smoothing_matches_scipy_inside_and_keeps_the_edges():
    from scipy.signal import savgol_filter

    frames = torch.randn(2, 60, 5, dtype=torch.float64)
    out = savgol_smooth(frames, 7, 2, start=5)
    expected = savgol_filter(frames[:, 5:].numpy(), 7, 2, axis=1)
    torch.testing.assert_close(out[:, 8:57], torch.from_numpy(expected[:, 3:-3]))
    torch.testing.assert_close(out[:, :8], frames[:, :8])  # before start and the range's edge
    torch.testing.assert_close(out[:, 57:], frames[:, 57:])
    line = torch.arange(60, dtype=torch.float64).reshape(1, 60, 1) ** 2  # a parabola passes
    torch.testing.assert_close(savgol_smooth(line, 7, 2), line)
    torch.testing.assert_close(savgol_smooth(frames[:, :5], 7, 2), frames[:, :5])
    with pytest.raises(ValueError, match="odd"):
        savgol_smooth(frames, 6, 2)


def test_sampler_is_deterministic_for_a_seed():
    flow = FlowMatching()

    def denoise(x_t, t):
        return 0.5 * x_t

    a = flow.sample(denoise, (2, 3), generator=torch.Generator().manual_seed(7))
    b = flow.sample(denoise, (2, 3), generator=torch.Generator().manual_seed(7))
    c = flow.sample(denoise, (2, 3), generator=torch.Generator().manual_seed(8))
    torch.testing.assert_close(a, b)
    assert not torch.allclose(a, c)
    with pytest.raises(ValueError, match="solver"):
        FlowMatching(solver="rk4")


@pytest.mark.parametrize("frames", [1, 7, 59, 60, 61, 113, 500])
def test_streaming_returns_exactly_the_audio_frames_and_joins_seamlessly(frames):
    audio = (
        torch.arange(frames, dtype=torch.float32)
        .reshape(1, frames, 1)
        .expand(2, frames, 3)
        .contiguous()
    )
    seen = []

    def window(audio_window, seed):
        seen.append(audio_window.shape[1])
        return audio_window  # the "motion" is the audio: the output must equal it exactly

    seed = torch.zeros(2, 8, 3)
    seed[:, : min(8, frames)] = audio[:, :8]
    if frames < 8:
        seed[:, frames:] = audio[:, -1:]
    out = stream_windows(window, audio, seed, window=60, seed_frames=8)
    assert out.shape == (2, frames, 3)
    torch.testing.assert_close(out, audio)
    assert set(seen) == {60}
    torch.testing.assert_close(overlap_windows(lambda a: 2 * a, audio, 60, 8), 2 * audio)


def test_streaming_seeds_each_window_with_the_previous_windows_tail():
    seeds = []

    def window(audio_window, seed):
        seeds.append(seed.clone())
        return torch.full((1, 60, 1), float(len(seeds)))

    stream_windows(window, torch.zeros(1, 200, 1), torch.zeros(1, 8, 1))
    assert torch.all(seeds[1] == 1) and torch.all(seeds[2] == 2)
    with pytest.raises(ValueError, match="seed must have 8 frames"):
        stream_windows(window, torch.zeros(1, 20, 1), torch.zeros(1, 4, 1))


@pytest.mark.parametrize("join", ["average", "crossfade"])
def test_windows_join_by_averaging_or_crossfading(join):
    def window(audio_window, seed):
        return torch.full((1, 60, 1), 10.0)

    seed = torch.zeros(1, 8, 1)
    out = stream_windows(
        lambda a, s: window(a, s) + (s.mean() > 0) * 10.0, torch.zeros(1, 112, 1), seed,
        join=join,
    )  # fmt: skip
    # window 1 gives 10 everywhere, window 2 (seeded with 10s) gives 20
    second = out[0, 52:60, 0]
    if join == "average":
        torch.testing.assert_close(out[0, :8, 0], torch.full((8,), 10.0))  # its own frames
        torch.testing.assert_close(second, torch.full((8,), 15.0))
    else:
        assert out[0, 0, 0] < out[0, 7, 0] < 10.0  # faded in from the given seed
        assert 10.0 < second[0] < second[-1] < 20.0
    with pytest.raises(ValueError, match="join"):
        stream_windows(window, torch.zeros(1, 60, 1), seed, join="max")


def test_postprocessing_runs_on_each_window_before_its_tail_seeds_the_next():
    seeds = []

    def window(audio_window, seed):
        seeds.append(seed.clone())
        return torch.ones(1, 60, 1)

    out = stream_windows(
        window, torch.zeros(1, 112, 1), torch.zeros(1, 8, 1), postprocess=lambda m: 3 * m
    )
    assert torch.all(seeds[1] == 3)
    torch.testing.assert_close(out, torch.full((1, 112, 1), 3.0))
