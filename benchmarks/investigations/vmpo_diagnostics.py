"""Short V-MPO diagnostic runs: learning curves of the quantities that say why a run stalls.

Per train loop it records the env steps, learner steps, the mean training return and the
learner's averages of η, α_μ, α_Σ, the two KLs (Eq. 2.9-2.10), the value loss (Eq. 2.12, on
PopArt-normalised targets), the advantage mean / std (in units of σ), PopArt σ and the E-step's
effective sample size 1 / Σ ψ² (out of |D̃| = top_fraction · B · n); a deterministic evaluation
every ``--eval-every`` env steps.

    python benchmarks/investigations/vmpo_diagnostics.py vmpo-hopper --steps 60000 multiplier_lr=1e-2

Positional: a preset name, then ``key=value`` overrides. Writes JSON lines to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from taskrl.config import apply_overrides
from taskrl.presets import get_preset
from taskrl.trainers.vmpo import VMPOTrainer

KEYS = ("eta", "alpha_mu", "alpha_sigma", "kl_mean", "kl_cov", "value_loss", "adv_mean",
        "adv_std", "policy_std", "popart_sigma", "e_step_ess", "top_count", "return_mean")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("preset")
    ap.add_argument("overrides", nargs="*")
    ap.add_argument("--steps", type=int, default=50_000)
    ap.add_argument("--eval-every", type=int, default=10_000)
    ap.add_argument("--eval-episodes", type=int, default=3)
    ap.add_argument("--out", default="")
    args = ap.parse_args(argv)
    cfg = apply_overrides(get_preset(args.preset), [*args.overrides,
                                                    f"eval_episodes={args.eval_episodes}"])
    tr = VMPOTrainer(cfg)
    out = open(args.out, "w") if args.out else None  # noqa: SIM115 (closed below)
    t0, next_eval, returns = time.time(), args.eval_every, []
    while tr.env_steps < args.steps:
        m = tr.train_loop()
        if "train_return" in m:
            returns.append(m["train_return"])
        row = {"env_steps": tr.env_steps, "learner_steps": tr.learner_steps,
               "wall_s": round(time.time() - t0, 1)}
        row.update({k: m[k] for k in KEYS if k in m})
        if tr.env_steps >= next_eval:
            row["eval_return"] = tr.evaluate()["eval_return"]
            row["train_return"] = float(np.mean(returns[-20:])) if returns else float("nan")
            next_eval += args.eval_every
            print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                           for k, v in row.items()), flush=True)
        if out:
            out.write(json.dumps(row) + "\n")
    if out:
        out.close()


if __name__ == "__main__":
    main(sys.argv[1:])
