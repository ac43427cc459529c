"""What every ``globaldiff-*`` command prints: third-party noise filtered in one place
(:func:`quiet_third_party`, called once at each command's start-up) and one timed line per stage
of a job (:func:`stage`).

    with stage("training the generator"):
        trainer.fit(...)
    # stage: training the generator ...
    # stage: training the generator ... done in 1 min 32 s
"""

from __future__ import annotations

import contextlib
import logging
import warnings
from collections.abc import Iterator
from time import perf_counter

log = logging.getLogger(__name__)

__all__ = ["format_duration", "quiet_third_party", "stage"]

# The loggers Lightning gives a console handler of its own at import time.
_LIGHTNING_LOGGERS = ("lightning", "lightning.pytorch", "lightning.fabric")


class _DropLitLoggerTip(logging.Filter):
    """Drops Lightning's advertisement for its cloud logger (an INFO record of every fit)."""

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        return not (message.startswith("💡 Tip:") and "litlogger" in message)


def quiet_third_party() -> None:
    """Filter the third-party messages a user of these commands cannot act on (idempotent).

    - Lightning's ``💡 Tip: For seamless cloud logging ... litlogger`` (an INFO record of the
      ``lightning.pytorch.utilities.rank_zero`` logger at every ``Trainer``): an advertisement.
    - ``isinstance(treespec, LeafSpec) is deprecated`` (a ``FutureWarning`` torch raises inside
      ``lightning/pytorch/utilities/_pytree.py`` at every fit): Lightning's code, not ours; a
      later Lightning release stops using ``LeafSpec``.

    Both are filtered by message and by origin (the logger; the warning's category and module), so
    a message of the same words from anywhere else still shows.

    It also makes each Lightning log record print once: the ``lightning`` package attaches a
    console handler (``INFO: ...``) to its logger at import, and its records then also propagate
    to the handlers that Hydra configured on the root logger (console and ``<run_dir>/*.log``).
    Where the root logger has handlers, Lightning's own are removed so that its records go through
    the root's alone (and into the run's log file); without them (the argparse commands) Lightning
    keeps its own. Hydra apps call this inside their task function, after Hydra set up logging.
    """
    warnings.filterwarnings(
        "ignore",
        message=r"`isinstance\(treespec, LeafSpec\)` is deprecated",
        category=FutureWarning,
        module=r"lightning\.pytorch\.utilities\._pytree",
    )
    rank_zero = logging.getLogger("lightning.pytorch.utilities.rank_zero")
    if not any(isinstance(f, _DropLitLoggerTip) for f in rank_zero.filters):
        rank_zero.addFilter(_DropLitLoggerTip())
    if logging.getLogger().hasHandlers():
        import lightning  # noqa: F401  (its import attaches the handlers removed here)

        for name in _LIGHTNING_LOGGERS:
            logger = logging.getLogger(name)
            for handler in list(logger.handlers):
                if type(handler) is logging.StreamHandler:  # Lightning's, not a file or a user's
                    logger.removeHandler(handler)
            logger.propagate = True


def format_duration(seconds: float) -> str:
    """``4.2 s``, ``12 s``, ``1 min 32 s``, ``2 h 05 min``: a duration as a person reads it."""
    if seconds < 10:
        return f"{seconds:.1f} s"
    whole = round(seconds)
    if whole < 60:
        return f"{whole} s"
    if whole < 3600:
        return f"{whole // 60} min {whole % 60} s"
    return f"{whole // 3600} h {whole % 3600 // 60:02d} min"


_depth = 0  # how many stages are open: a nested stage (a pretraining job's fit) is indented


@contextlib.contextmanager
def stage(description: str) -> Iterator[None]:
    """Log ``stage: <description> ...`` at the start of a block and ``... done in <time>`` at its
    end (``... failed after <time>`` if it raises; the exception propagates). Global rank 0 alone
    logs, so that a DDP job prints each stage once."""
    global _depth
    from ..distributed import rank_zero

    if not rank_zero():
        yield
        return
    name = "  " * _depth + description
    log.info("stage: %s ...", name)
    start = perf_counter()
    _depth += 1
    try:
        yield
    except BaseException:
        log.warning("stage: %s ... failed after %s", name, format_duration(perf_counter() - start))
        raise
    finally:
        _depth -= 1
    log.info("stage: %s ... done in %s", name, format_duration(perf_counter() - start))
