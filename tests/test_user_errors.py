"""Every error a user's mistake causes is a ``UserError`` (issue 24 item 4).

The user-facing modules (the command lines and the public API of ``confounded_envs``
and ``potentials``) raise no bare ``ValueError``/``TypeError``: a user's mistake is a
:class:`confounded_envs.errors.UserError`, which the CLIs print as one line, and which
is still a ``ValueError``. The few that remain are programming errors, listed in
:data:`ALLOWED` with the reason. The rest of the file checks that the raises converted
here are UserErrors.
"""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from confounded_envs.errors import UserError

ROOT = Path(__file__).resolve().parents[1]

# The user-facing modules: what a user runs (every module with a main() or argparse is
# checked to be here) or imports (the packages' public API and the modules their docs
# name). Internal machinery (training loops, engines, statistics) is not listed.
USER_FACING = [
    "confounded_envs/__init__.py",
    "confounded_envs/argparsing.py",
    "confounded_envs/checkpoints.py",
    "confounded_envs/config_fields.py",
    "confounded_envs/errors.py",
    "confounded_envs/ids.py",
    "confounded_envs/masks.py",
    "confounded_envs/potential.py",
    "confounded_envs/registration.py",
    "confounded_envs/registry.py",
    "confounded_envs/testing.py",
    "confounded_envs/wrappers/__init__.py",
    "confounded_envs/wrappers/adroit_reward.py",
    "confounded_envs/wrappers/mask_observation.py",
    "confounded_envs/wrappers/shaping.py",
    "confounded_envs/wrappers/vector/__init__.py",
    "confounded_envs/wrappers/vector/mask_observation.py",
    "confounded_envs/wrappers/vector/shaping.py",
    "confounded_envs/benchmark/__init__.py",
    "confounded_envs/benchmark/__main__.py",
    "confounded_envs/benchmark/cli.py",
    "confounded_envs/benchmark/config.py",
    "confounded_envs/benchmark/envs.py",
    "confounded_envs/benchmark/evaluation.py",
    "confounded_envs/benchmark/executors.py",
    "confounded_envs/benchmark/plan.py",
    "confounded_envs/benchmark/prereg.py",
    "confounded_envs/benchmark/protocol.py",
    "confounded_envs/benchmark/results.py",
    "confounded_envs/benchmark/summarize.py",
    "potentials/__init__.py",
    "potentials/__main__.py",
    "potentials/checkpoint_report.py",
    "potentials/demo.py",
    "potentials/diagnose.py",
    "potentials/evaluation_data.py",
    "potentials/exact.py",
    "potentials/fit.py",
    "potentials/hyperparams.py",
    "potentials/minari_io.py",
    "potentials/phi_mean.py",
    "potentials/dataset_ids.py",
    "potentials/replacement.py",
    "potentials/install_refits.py",
    "potentials/transitions.py",
    "potentials/collect/__init__.py",
    "potentials/collect/__main__.py",
    "potentials/collect/cli.py",
    "potentials/collect/levels.py",
    "potentials/collect/record.py",
    "potentials/collect/report.py",
    "potentials/collect/behaviour_sac.py",
    "potentials/collect/tiny.py",
    "potentials/collect/train.py",
    "potentials/collect/workdir.py",
]

BARE = ("ValueError", "TypeError")

# (module, enclosing function, exception): programming errors, not a user's mistake.
ALLOWED = {
    # Reached only with a test name that diagnose() has already checked against TESTS.
    ("potentials/diagnose.py", "_test_arrays", "ValueError"),
    # Called only with the config classes of the fit and the benchmark; anything else is
    # a bug in the caller.
    ("confounded_envs/config_fields.py", "field_docs", "TypeError"),
}


def _bare_raises(path: Path) -> list[tuple[str, str, int]]:
    """``(function, exception, line)`` of each ``raise ValueError/TypeError[(...)]``."""
    found = []

    def visit(node: ast.AST, where: str) -> None:
        for child in ast.iter_child_nodes(node):
            name = where
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = f"{where}.{child.name}" if where else child.name
            if isinstance(child, ast.Raise) and child.exc is not None:
                exc = child.exc.func if isinstance(child.exc, ast.Call) else child.exc
                if isinstance(exc, ast.Name) and exc.id in BARE:
                    found.append((name.rsplit(".", 1)[-1], exc.id, child.lineno))
            visit(child, name)

    visit(ast.parse(path.read_text(), str(path)), "")
    return found


def test_user_facing_modules_exist():
    assert [m for m in USER_FACING if not (ROOT / m).is_file()] == []


def test_every_command_line_is_user_facing():
    clis = []
    for pkg in ("confounded_envs", "potentials"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            tree = ast.parse(path.read_text(), str(path))
            has_main = any(isinstance(n, ast.FunctionDef) and n.name == "main" for n in tree.body)
            imports_argparse = any(
                isinstance(n, ast.Import) and any(a.name == "argparse" for a in n.names)
                for n in ast.walk(tree)
            )
            if has_main or imports_argparse:
                clis.append(path.relative_to(ROOT).as_posix())
    assert clis and [m for m in clis if m not in USER_FACING] == []


def test_no_bare_value_or_type_error_in_user_facing_modules():
    found = [
        f"{m}:{line} raise {exc} in {fn}()"
        for m in USER_FACING
        for fn, exc, line in _bare_raises(ROOT / m)
        if (m, fn, exc) not in ALLOWED
    ]
    assert found == [], "raise UserError (confounded_envs.errors) for a user's mistake"


def test_allow_list_has_no_stale_entries():
    present = {(m, fn, exc) for m in USER_FACING for fn, exc, _ in _bare_raises(ROOT / m)}
    assert ALLOWED - present == set()


def test_the_scan_finds_a_bare_raise(tmp_path):
    src = tmp_path / "m.py"
    src.write_text(
        "def f(x):\n    if x:\n        raise ValueError('x')\n    raise TypeError\n"
        "def g():\n    raise UserError('fine')\n"
    )
    assert _bare_raises(src) == [("f", "ValueError", 3), ("f", "TypeError", 4)]


# -- the raises converted to UserError ------------------------------------------------


def test_mask_split_of_another_width():
    from confounded_envs.masks import Mask

    with pytest.raises(UserError, match="observation has 10 dims but this mask is for 11"):
        Mask.create([2], 11).split(np.zeros((3, 10)))


def test_not_a_potential_is_a_user_error_and_still_a_type_error():
    from confounded_envs.potential import NotAPotentialError, as_potential

    with pytest.raises(NotAPotentialError, match="cannot use int as a potential; pass") as e:
        as_potential(42)  # type: ignore[arg-type]
    assert isinstance(e.value, UserError) and isinstance(e.value, TypeError)


@pytest.mark.parametrize(
    "network, match",
    [
        ({"heads": ["v0", "zz"], "reduce": "min"}, "CheckpointError: checkpoint has no tensors"),
        ({"heads": ["v0", "v1"], "reduce": "max"}, "CheckpointError: unknown reduce 'max'"),
    ],
)
def test_checkpoint_network_spec_errors(tmp_path, network, match):
    import json

    from confounded_envs.checkpoints import CheckpointError, load_checkpoint
    from confounded_envs.potential import MLPPotential
    from confounded_envs.testing import write_random_checkpoint

    weights = write_random_checkpoint(tmp_path / "causal")
    meta_path = weights.with_suffix(".json")
    meta = json.loads(meta_path.read_text())
    meta_path.write_text(json.dumps({**meta, "network": network}))
    with pytest.raises(CheckpointError, match=match):
        MLPPotential(load_checkpoint(weights))


def test_random_checkpoint_for_a_base_id(tmp_path):
    from confounded_envs.testing import write_random_checkpoint

    with pytest.raises(UserError, match="'Hopper-v5' is not a confounded ID"):
        write_random_checkpoint(tmp_path / "causal", env_id="Hopper-v5")


def test_result_writer_refuses_bad_returns(tmp_path):
    from confounded_envs.benchmark import ResultWriter

    w = ResultWriter(tmp_path, "ConfoundedHopper-v5-mask2", "my_algo", seed=0)
    with pytest.raises(UserError, match="non-empty 1-D"):
        w.write_eval(100, [])
    with pytest.raises(UserError, match="must be finite"):
        w.write_eval(100, [1.0, float("nan")])
    w.write_eval(100, [1.0, 2.0])
    with pytest.raises(UserError, match="same number of returns"):
        w.write_eval(200, [1.0])
    again = ResultWriter(tmp_path, "ConfoundedHopper-v5-mask2", "my_algo", seed=0)
    with pytest.raises(UserError, match="run with other settings"):
        again.write_eval(200, [1.0])


def test_record_episodes_needs_one_budget():
    from potentials.collect import record_episodes

    with pytest.raises(UserError, match="exactly one of n_steps and n_episodes"):
        record_episodes(None, lambda o: o)  # type: ignore[arg-type]


def test_write_dataset_of_no_episodes(minari_tmp):
    from potentials.minari_io import write_dataset

    with pytest.raises(UserError, match="no episodes to write"):
        write_dataset("test/none/empty-v0", [], "Hopper-v5", algorithm_name="x", description="x")


def test_transitions_of_unequal_rows():
    from potentials.transitions import Transitions

    z = np.zeros
    with pytest.raises(UserError, match=r"Transitions.next_obs has 2 rows, not 3"):
        Transitions(
            obs=z((3, 2)),
            actions=z((3, 1)),
            rewards=z(3),
            next_obs=z((2, 2)),
            terminated=z(3, bool),
            truncated=z(3, bool),
            episode=z(3, int),
            hidden_obs=z((3, 1)),
            next_hidden_obs=z((3, 1)),
            dataset_index=z(3, int),
            env_id="ConfoundedHopper-v5-mask2",
            base_id="Hopper-v5",
            mask=(2,),
            dataset_ids=("arrays",),
            action_low=-np.ones(1),
            action_high=np.ones(1),
        )


@pytest.mark.parametrize(
    "args, message",
    [
        (["--task", "Foo-v5"], "unknown task 'Foo-v5'; give one of AdroitHandDoor-v1"),
        (["--n", "0"], "argument --n: must be an integer > 0"),
    ],
)
def test_make_test_sample_bad_input_is_one_line(args, message):
    import subprocess
    import sys

    r = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "make_test_sample.py"), *args],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and message in r.stderr.splitlines()[-1], r.stderr  # the last line


def test_pretrain_potentials_without_an_env_is_refused():
    # Without --env its loop fits nothing; it once exited 0, looking like a finished refit.
    import subprocess
    import sys

    r = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "pretrain_potentials.py"), "--budget", "paper"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2, r.stderr
    assert "name the confounded IDs to fit with --env" in r.stderr.splitlines()[-1], r.stderr
