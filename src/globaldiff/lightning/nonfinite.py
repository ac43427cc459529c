"""A diverged run stops at the step it diverged and says so; no checkpoint gets non-finite weights.

Without this, a learning rate that is too high gives ``nan`` losses from some step on while the
run goes on, exits 0 and writes ``last.ckpt`` with NaN weights (and a diverged pretraining job
would leave a NaN VAE in the shared cache for every later job). :class:`NonFiniteGuard` checks
every loss term of each training step before its backward pass. On the first one that is not
finite it raises :class:`~globaldiff.faults.TrainingDiverged` naming the step and the terms: the
weights are those of the step before (finite), and nothing is saved after. ``globaldiff.training``
turns that into a ``diverged`` record and a non-zero exit status.

Cost: the check is one small kernel per step and one host sync per ``every_n_steps`` steps. On a
CPU a sync costs nothing (the loss is already computed when the check runs), so the default checks
every step there; on an accelerator it checks every ``log_every_n_steps`` steps (the interval at
which Lightning syncs the logged losses anyway), remembering on the device which terms were not
finite and at which step first. A run then stops at the check, up to that many steps after the
divergence, and reports its first step; the weights of those last steps are not finite, but they
are never saved, because every checkpoint save checks the pending flags and the weights it is
about to write first (:meth:`NonFiniteGuard.on_save_checkpoint`).

Under DDP the check is one all-reduce (the flags, and the first step, across ranks), so one rank's
non-finite loss stops every rank at the same step, before the gradients are averaged.

Skipping a bad batch instead (``skip_nonfinite``) was left out on purpose: the data are checked
for NaN when they are read (docs/bad-inputs.md) and the precision is fp32 or bf16 (no fp16 loss
scale that overflows), so a non-finite loss here means diverged weights, which a skip would hide.
"""

from __future__ import annotations

import logging

import lightning as L
import torch

from ..faults import TrainingDiverged
from ..utils.checkpoint import nonfinite_tensors

log = logging.getLogger(__name__)

__all__ = ["InjectNonFinite", "NonFiniteGuard"]

_NO_STEP = float(2**62)


class NonFiniteGuard(L.Callback):
    """Stop training at the first non-finite loss term; refuse to save non-finite weights.

    ``every_n_steps``: how often the flags are read on the host (``None``: every step on a CPU,
    every ``trainer.log_every_n_steps`` steps on an accelerator). The loss terms are the module's
    ``loss_terms`` (a dict of the step's terms, set by the generator and the VAE), else the
    loss itself.
    """

    def __init__(self, every_n_steps: int | None = None):
        if every_n_steps is not None and every_n_steps < 1:
            raise ValueError(f"every_n_steps must be >= 1 or null, got {every_n_steps}")
        self.every_n_steps = every_n_steps
        self._every = 1
        self._names: tuple[str, ...] = ()
        self._bad: torch.Tensor | None = None  # (n_terms,) bool, on the module's device
        self._first: torch.Tensor | None = None  # () float, the first bad step or _NO_STEP

    def setup(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        if self.every_n_steps is not None:
            self._every = int(self.every_n_steps)
        elif pl_module.device.type == "cpu":
            self._every = 1
        else:
            self._every = max(1, int(trainer.log_every_n_steps))
        self._bad = self._first = None

    def on_before_backward(
        self, trainer: L.Trainer, pl_module: L.LightningModule, loss: torch.Tensor
    ) -> None:
        terms = getattr(pl_module, "loss_terms", None) or {"loss": loss}
        names = tuple(terms)
        if names != self._names and self._bad is not None:
            self._check(trainer)  # the terms changed (another stage): settle the old flags first
            self._bad = None
        self._names = names
        with torch.no_grad():
            flags = torch.stack(
                [
                    ~torch.isfinite(
                        v.detach() if isinstance(v, torch.Tensor) else loss.new_tensor(float(v))
                    ).all()
                    for v in terms.values()
                ]
            )
            step = torch.tensor(float(trainer.global_step), device=flags.device)
            if self._bad is None:
                self._bad = flags
                self._first = torch.where(flags.any(), step, torch.full_like(step, _NO_STEP))
            else:
                self._first = torch.where(flags.any() & ~self._bad.any(), step, self._first)
                self._bad = self._bad | flags
        if trainer.global_step % self._every == 0 or self._every == 1:
            self._check(trainer)

    def _check(self, trainer: L.Trainer) -> None:
        """Read the flags (one host sync; one all-reduce under DDP) and raise if any is set."""
        if self._bad is None:
            return
        state = torch.cat([self._bad.float(), -self._first.reshape(1)])
        if trainer.world_size > 1:  # every rank stops where the first one diverged
            state = trainer.strategy.reduce(state, reduce_op="max")
        state = state.cpu()
        bad = state[:-1] > 0
        if not bool(bad.any()):
            return
        terms = [name for name, flag in zip(self._names, bad.tolist(), strict=True) if flag]
        raise TrainingDiverged(int(-state[-1]), terms)

    def on_save_checkpoint(self, trainer: L.Trainer, pl_module: L.LightningModule, checkpoint):
        # Every save reads the pending flags first: with a deferred check, the steps since the last
        # check may have diverged, and their weights must not be written.
        self._check(trainer)
        bad = nonfinite_tensors(checkpoint.get("state_dict") or {})
        flag = torch.tensor([1.0 if bad else 0.0])
        if trainer.world_size > 1:
            flag = trainer.strategy.reduce(flag.to(pl_module.device), reduce_op="max").cpu()
        if float(flag) > 0:
            raise TrainingDiverged(
                trainer.global_step,
                [f"weights:{name}" for name in bad] or ["weights (another rank)"],
            )


class InjectNonFinite(L.Callback):
    """A fault injector for checking a setup (``debug=nonfinite``): at optimizer step ``step``,
    on ``rank`` (every rank when ``None``), fill the batch's motion with NaN
    (``where="loss"``: every loss term goes NaN) or, after the step, one weight
    (``where="weights"``: what a checkpoint save must refuse)."""

    def __init__(self, step: int, rank: int | None = None, where: str = "loss"):
        if where not in ("loss", "weights"):
            raise ValueError(f"where must be loss or weights, got {where!r}")
        self.step, self.rank, self.where = int(step), rank, where

    def _here(self, trainer: L.Trainer) -> bool:
        return trainer.global_step == self.step and self.rank in (None, trainer.global_rank)

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if self.where == "loss" and self._here(trainer):
            log.warning("debug: NaN injected into the batch of step %d", self.step)
            # the motion, not the skeleton: a NaN rest pose is refused as bad input first
            values = [batch["motion"]] if isinstance(batch, dict) and "motion" in batch else batch
            for value in values.values() if isinstance(values, dict) else values:
                if isinstance(value, torch.Tensor) and value.is_floating_point():
                    value.fill_(float("nan"))

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        # global_step has moved on: the step just taken is global_step - 1
        taken = trainer.global_step - 1
        if (
            self.where == "weights"
            and taken == self.step
            and self.rank in (None, trainer.global_rank)
        ):
            log.warning("debug: NaN injected into a weight after step %d", self.step)
            with torch.no_grad():
                next(pl_module.parameters()).view(-1)[0] = float("nan")
