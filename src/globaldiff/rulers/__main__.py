"""Ship the rulers of the default synthetic corpus (maintainers; ``CONTRIBUTING.md``).

    python -m globaldiff.rulers [--cache data/cache/pretrained]

finds (or, with ``--build``, trains) the default config's pretrained FGD evaluator, its body and
hand part evaluators and the quickstart's L_m VAE, exports each as weights into this package and
writes ``manifest.json``. The published figures must then be re-measured with them.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

from ..utils.io import file_sha256
from ..utils.machine import cpu_model
from . import MANIFEST, RULER_DIR, export

# What each shipped network needs to measure; the rest of its checkpoint stays out.
DROPPED = {
    "evaluator": ("autoencoder.decoder.",),
    "vae": ("vae.dec_", "vae.out_norm.", "vae.out_proj."),
}
ENTRIES = (("evaluator", None), ("evaluator", "body"), ("evaluator", "hands"), ("vae", None))


def _commit() -> str | None:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True,
            cwd=RULER_DIR,
        ).stdout.strip()  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return None


def main(argv: list[str] | None = None) -> int:
    import torch

    from ..config import load_config
    from ..pretrained import key_digest, pretrained_checkpoint
    from ..training import train

    parser = argparse.ArgumentParser(prog="python -m globaldiff.rulers", description=__doc__)
    parser.add_argument("--build", action="store_true", help="train what is not cached")
    parser.add_argument("--ruler", default="synthetic-v2", help="the name tables show")
    args = parser.parse_args(argv)
    cfg = load_config([])
    files = {}
    for task, part in ENTRIES:
        name, digest = key_digest(cfg, task, part)
        ckpt = pretrained_checkpoint(
            cfg, task, part, train if args.build else None, use_shipped=False
        )
        out = RULER_DIR / f"{name}-{digest}.pt"
        meta = export(ckpt, out, DROPPED[task])
        files[out.name] = {
            "name": name,
            "key_digest": digest,
            "sha256": file_sha256(out),
            "bytes": out.stat().st_size,
            "global_step": meta["global_step"],
            "validation_summary": meta["validation_summary"],
            "dropped": list(DROPPED[task]),
        }
        print(f"{out.name}: {out.stat().st_size / 1e6:.2f} MB, step {meta['global_step']}")
    manifest = {
        "ruler": args.ruler,
        "trained_on": {
            "cpu": cpu_model(),
            "threads": torch.get_num_threads(),
            "cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "torch": torch.__version__,
            "commit": _commit(),
        },
        "files": files,
    }
    MANIFEST.write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    print(f"wrote {MANIFEST}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
