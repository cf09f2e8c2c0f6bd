"""Record ``phi_mean`` in every packaged causal checkpoint and update the package registry.

    python scripts/add_phi_mean.py

For each causal checkpoint of ``registry.yaml`` this computes ``phi_mean`` (the mean of
the potential as the env applies it, on the task's committed sample
``tests/data/<task>_sample.npz``; see ``potentials.phi_mean``), rewrites the checkpoint's
JSON (the weights are unchanged), replaces that JSON's ``metadata_sha256`` in
``registry.yaml`` (only that hash: the file's comments and order stay) and regenerates
``docs/checkpoints.md``. Deterministic: a second run changes nothing.
"""

from __future__ import annotations

from confounded_envs.checkpoints import sha256_file
from confounded_envs.registry import CONSTANT_SOURCE, PACKAGE_DIR, package_registry
from potentials import checkpoint_report
from potentials.phi_mean import add_phi_mean

ROOT = PACKAGE_DIR.parent
REGISTRY = ROOT / "registry.yaml"


def main() -> None:
    text = REGISTRY.read_text()
    rows = []
    for (env_id, method), entry in sorted(package_registry().checkpoints.items()):
        if method != CONSTANT_SOURCE:
            continue
        meta = add_phi_mean(entry.path)
        new = sha256_file(entry.path.with_suffix(".json"))
        old = entry.metadata_sha256
        if old is not None and old != new:
            # A sha256 occurs once in the file; anything else means the file is not ours.
            assert text.count(old) == 1, f"{old} is not listed exactly once in {REGISTRY}"
            text = text.replace(old, new)
        rows.append(f"| `{env_id}` | {meta.phi_mean:.3f} | `{meta.phi_mean_data}` |")
    REGISTRY.write_text(text)
    package_registry.cache_clear()
    if checkpoint_report.write_doc():
        raise SystemExit(f"phi_mean added, but {checkpoint_report.DOC_COMMAND} failed (above)")
    print("| env | phi_mean | data |\n|---|---:|---|\n" + "\n".join(rows))


if __name__ == "__main__":
    main()
