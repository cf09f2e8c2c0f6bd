"""``python -m potentials.fit``: offline data -> a potential checkpoint the env loads.

Example:
    python -m potentials.fit --env ConfoundedHopper-v5-mask2 --method causal \\
        --dataset confounded/hopper/simple-v1 --dataset confounded/hopper/medium-v1 \\
        --dataset confounded/hopper/expert-v1 --out checkpoints --register

writes ``checkpoints/ConfoundedHopper-v5-mask2/causal.{safetensors,json}`` (and the
fit's snapshots and CSV logs in ``causal.run/``), prints the ``registry.yaml``
entry, and with ``--register`` adds it to the user registry so that
``gym.make("ConfoundedHopper-v5-mask2", shaping="causal")`` uses it. Started
again with the same command, a killed fit resumes from its last epoch.
``python -m potentials.fit --method cql --help`` lists the method's flags.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import importlib
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from confounded_envs.argparsing import (
    DefaultsHelpFormatter,
    OneLineErrorParser,
    add_register_flag,
    add_threads_flag,
)
from confounded_envs.config_fields import add_field_flags
from confounded_envs.config_fields import field_docs as field_docs  # its old home was here
from confounded_envs.errors import UserError, run_cli
from confounded_envs.registry import CONSTANT, CONSTANT_SOURCE
from potentials.diskfull import disk_full_is_user_error
from potentials.hyperparams import FitConfig, check_config

if TYPE_CHECKING:
    from potentials.training import FitOutput

__all__ = ["METHOD_SPECS", "build_parser", "fit", "evaluate_checkpoint", "main"]

# method -> (module, config class, fit function); imported lazily (torch is heavy).
METHOD_SPECS = {
    "causal": ("potentials.causal", "CausalConfig", "fit_causal"),
    "cql": ("potentials.cql", "CQLConfig", "fit_cql"),
    "trex": ("potentials.trex", "TREXConfig", "fit_trex"),
}


PROG = "python -m potentials.fit"
DESCRIPTION = (
    "Fit a potential from offline data: writes <out>/<env>/<method>.{safetensors,json}, which "
    "gym.make(env, shaping=...) loads. Rerun the same command to resume a killed fit."
)


def method(name: str) -> tuple[type[FitConfig], Callable[..., FitOutput]]:
    if name not in METHOD_SPECS:
        raise UserError(f"unknown method {name!r}; choose one of {list(METHOD_SPECS)}")
    mod, cfg, fn = METHOD_SPECS[name]
    m = importlib.import_module(mod)
    return getattr(m, cfg), getattr(m, fn)


def _add_config_flags(p: argparse.ArgumentParser, cls: type[FitConfig]) -> None:
    g = p.add_argument_group(f"{cls.__name__} (the method's hyperparameters)")
    add_field_flags(g, cls)  # help from the field docs, type= from cls.RANGES


def build_parser(method_name: str = "causal") -> argparse.ArgumentParser:
    """The CLI's parser, with the flags of ``method_name``'s config."""
    p = OneLineErrorParser(
        prog=PROG, description=DESCRIPTION, formatter_class=DefaultsHelpFormatter
    )
    p.add_argument("--env", required=True, help="confounded env ID, e.g. ConfoundedHopper-v5-mask2")
    p.add_argument(
        "--method",
        choices=list(METHOD_SPECS),
        default="causal",
        help="the potential: causal upper bound, CQL or T-REX",
    )
    p.add_argument(
        "--dataset",
        action="append",
        required=True,
        help="Minari dataset ID; repeat to pool several (e.g. simple, medium, expert)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=Path("checkpoints"),
        help="output dir: <out>/<env>/<method>.{safetensors,json} and <method>.run/",
    )
    add_register_flag(p, "add the checkpoint to")
    p.add_argument("--device", default="auto", help="auto (CUDA if present), cpu or cuda")
    add_threads_flag(p)
    p.add_argument("--download", action="store_true", help="try Minari's remote for missing data")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    _add_config_flags(p, method(method_name)[0])
    return p


def parse_args(argv: Sequence[str] | None) -> tuple[argparse.Namespace, Any]:
    """(the flags, the method's config made from them)."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--method", default="causal")
    known, _ = pre.parse_known_args(argv)
    if known.method == CONSTANT:
        raise UserError(
            f"method {CONSTANT!r} is never fitted: it is derived from the {CONSTANT_SOURCE} "
            f"checkpoint (phi = its phi_mean, which `{PROG} --method {CONSTANT_SOURCE}` "
            f"records); use gym.make(ID, shaping={CONSTANT!r})."
        )
    name = known.method if known.method in METHOD_SPECS else "causal"
    args = build_parser(name).parse_args(argv)
    cls, _ = method(name)
    fields = {f.name for f in dataclasses.fields(cls)}
    cfg = cls(**{k: v for k, v in vars(args).items() if k in fields})
    return args, cfg


def evaluate_checkpoint(weights: Path, tr, scale, gamma: float) -> dict[str, Any]:
    """Apply the written checkpoint exactly as the env does and summarise it on the data.

    Per dataset: the mean potential and the mean normalised discounted
    return-to-go; overall: the share of states whose potential is at least the
    return-to-go (an upper bound should hold on the large majority).
    """
    from confounded_envs.checkpoints import load_checkpoint
    from confounded_envs.potential import MLPPotential
    from potentials.evaluation_data import normalised_rtg, potential_values

    phi = potential_values(MLPPotential(load_checkpoint(weights)), tr.obs)
    rtg = normalised_rtg(tr, scale.mean, scale.std, gamma)
    per = {}
    for k, ds in enumerate(tr.dataset_ids):
        sel = tr.dataset_index == k
        per[ds] = {
            "mean_potential": float(phi[sel].mean()),
            "mean_rtg": float(rtg[sel].mean()),
            "share_potential_ge_rtg": float((phi[sel] >= rtg[sel]).mean()),
        }
    return {
        "finite": bool(np.isfinite(phi).all()),
        "per_dataset": per,
        "share_potential_ge_rtg": float((phi >= rtg).mean()),
    }


def cost_record(run_dir: Path) -> dict[str, Any] | None:
    """The fit's wall and CPU seconds (summed over resumes), torch threads and machine."""
    import torch

    from confounded_envs.provenance import machine
    from potentials.training import fit_cost

    cost = fit_cost(run_dir)
    if cost is None:  # a method that does not train through the Trainer
        return None
    return {**cost, "torch_threads": torch.get_num_threads(), "machine": machine()}


def fit(
    env_id: str,
    method_name: str,
    dataset_ids: Sequence[str],
    cfg: Any,
    out: Path,
    progress: bool = True,
    download: bool = False,
    command: str | None = None,
) -> tuple[Path, dict[str, Any]]:
    """Load, normalise, fit, write the checkpoint and evaluate it; returns (weights, metrics).

    The evaluation on the data, what the fit cost (``cost``: wall and CPU seconds, torch
    threads, the CPU) and the command, when given, are stored in the checkpoint's
    metadata ``metrics``, so ``docs/checkpoints.md`` is made from the files.
    A causal fit also records ``phi_mean`` (the constant of ``shaping="constant"``): on
    the task's committed sample when the checkout has one, else on the fitting data.
    """
    from potentials.export import checkpoint_stem, write_checkpoint
    from potentials.normalisation import normalise
    from potentials.transitions import load_transitions

    _, fit_fn = method(method_name)
    check_config(cfg)  # before any file is written, also for a config changed in place
    tr = load_transitions(dataset_ids, env_id, download=download)
    arrays, norm, scale = normalise(tr)
    run_dir = checkpoint_stem(out, env_id, method_name).with_suffix(".run")
    # every fit takes the reward scale; the causal fit's early stop measures in it
    result = fit_fn(arrays, cfg, run_dir, progress=progress, reward_scale=scale)
    gamma = getattr(cfg, "gamma", 0.99)
    write = functools.partial(
        write_checkpoint,
        out,
        method=method_name,
        tr=tr,
        fit=result,
        norm=norm,
        scale=scale,
        config=cfg,
        gamma=gamma,
    )
    weights = write()
    metrics = evaluate_checkpoint(weights, tr, scale, gamma)
    with disk_full_is_user_error(run_dir / "evaluation.json"):
        (run_dir / "evaluation.json").write_text(json.dumps(metrics, indent=2) + "\n")
    phi_mean: float | None = None
    phi_mean_data: str | None = None
    if method_name == CONSTANT_SOURCE:
        from confounded_envs.checkpoints import load_checkpoint
        from potentials.phi_mean import phi_mean_of

        phi_mean, phi_mean_data = phi_mean_of(load_checkpoint(weights), tr)
    # Second write: the same weights with the evaluation, the cost (and phi_mean) in the
    # metadata.
    write(
        metrics={"evaluation": metrics, "command": command, "cost": cost_record(run_dir)},
        phi_mean=phi_mean,
        phi_mean_data=phi_mean_data,
    )
    return weights, metrics


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI: a user mistake is one ``error:`` line and exit 2, a bug a traceback."""
    return run_cli(lambda: _main(argv), PROG)


def _main(argv: Sequence[str] | None) -> int:
    args, cfg = parse_args(argv)
    import torch

    from confounded_envs.registry import add_checkpoint_entry, user_registry_path
    from potentials.training import resolve_device

    torch.set_num_threads(args.threads)
    device = resolve_device(args.device)
    if device.type != "cpu":
        torch.set_default_device(device)
    command = f"{PROG} " + " ".join(sys.argv[1:] if argv is None else list(argv))
    weights, metrics = fit(
        args.env,
        args.method,
        args.dataset,
        cfg,
        args.out,
        progress=not args.no_progress,
        download=args.download,
        command=command,
    )
    print(f"wrote {weights} and {weights.with_suffix('.json')}")
    print(json.dumps(metrics, indent=2))
    if args.register:
        reg = user_registry_path() if args.register == "user" else Path(args.register)
        entry = add_checkpoint_entry(reg, args.env, args.method, weights)
        print(f"registered in {reg}")
    else:
        from confounded_envs.checkpoints import sha256_file

        entry = {
            "path": str(weights),
            "sha256": sha256_file(weights),
            "metadata_sha256": sha256_file(weights.with_suffix(".json")),
        }
    print(
        "registry.yaml entry:\n"
        + yaml.safe_dump({"checkpoints": {args.env: {args.method: entry}}}, sort_keys=False)
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
