"""Installing refits: winners only, never under a run that trained on the old potential."""

from __future__ import annotations

import json
import shutil

import pytest

from confounded_envs.checkpoints import checkpoint_paths, load_checkpoint, sha256_file
from confounded_envs.registry import PACKAGE_DIR, load_registry, package_registry
from potentials.install_refits import (
    RunUse,
    arms_loading,
    blocked_by,
    install,
    main,
    plans_open,
    runs_using,
    write_package_registry,
)
from potentials.replacement import Choice, Judged

ID = "ConfoundedHopper-v5-mask2"


def _run(root, name, sha, done=False, eval_csv=True, eval_every=100):
    run = root / name
    run.mkdir(parents=True)
    config = {"applied": {"potential_sha256": sha}, "eval_every": eval_every}
    (run / "config.json").write_text(json.dumps(config))
    if eval_csv:
        (run / "eval.csv").write_text("timesteps,mean_return\n")
    if done:
        (run / "done.json").write_text(json.dumps({"timesteps": 1000}))
    return run


def test_runs_using_finds_the_runs_of_a_potential_and_whether_they_finished(tmp_path):
    a = _run(tmp_path, "x/causal/seed0", "aaa")
    b = _run(tmp_path, "x/constant/seed1", "aaa", done=True)
    c = _run(tmp_path, "x/causal/seed3", "aaa", eval_csv=False)  # before its first eval
    _run(tmp_path, "x/causal/seed2", "bbb")  # another potential
    fit = tmp_path / "fit.run"  # a fit's config.json: no applied potential
    fit.mkdir()
    (fit / "config.json").write_text(json.dumps({"seed": 0}))
    (tmp_path / "damaged").mkdir()
    (tmp_path / "damaged" / "config.json").write_text("{not json")
    uses = runs_using("aaa", [tmp_path, tmp_path / "missing"])
    assert uses == [RunUse(a, False), RunUse(c, False), RunUse(b, True)]  # sorted by path


def test_an_unfinished_run_always_blocks_and_a_finished_one_until_asked():
    r = "r/seed0"
    assert "unfinished run" in blocked_by([RunUse(r, False)], replace_used=True)  # type: ignore[arg-type]
    finished = [RunUse(r, True)]  # type: ignore[arg-type]
    assert "--replace-used" in blocked_by(finished, replace_used=False)
    assert blocked_by(finished, replace_used=True) is None
    assert blocked_by([], replace_used=False) is None


def _dest(tmp_path) -> dict:
    """A package of its own: pretrained dir, registry (the package's head) and no plans."""
    registry = tmp_path / "registry.yaml"
    registry.write_text(
        (PACKAGE_DIR / "registry.yaml").read_text().split("\ncheckpoints:")[0]
        + "\ncheckpoints: {}\n"
    )
    return {"pretrained": tmp_path / "pretrained", "registry": registry, "plans": tmp_path}


def _choice(tmp_path, replace=True) -> Choice:
    """The packaged causal checkpoint of ID, copied as if it were a refit."""
    src = package_registry().checkpoints[(ID, "causal")].path
    dest = tmp_path / "refits" / ID / "causal.safetensors"
    dest.parent.mkdir(parents=True)
    for p in checkpoint_paths(src):
        shutil.copy2(p, dest.with_suffix(p.suffix))
    j = Judged(0.99, 0.5, 10, "sample")
    return Choice(ID, "causal", dest, j, j, replace, "test")


def test_install_keeps_the_potential_of_a_running_experiment(tmp_path):
    choice = _choice(tmp_path)
    sha = package_registry().checkpoints[(ID, "causal")].sha256
    runs = tmp_path / "runs"
    _run(runs, f"{ID}/constant/seed0", sha)
    pretrained = tmp_path / "pretrained"
    lines = install([choice], [runs], replace_used=True, **_dest(tmp_path))
    assert lines == [f"kept {ID} causal: the packaged one is the potential of 1 unfinished run "
                     f"({runs / ID / 'constant' / 'seed0'}): a run must end on the potential it "
                     "began with"]  # fmt: skip
    assert not pretrained.exists()


def test_install_copies_a_winner_once_its_runs_are_done_and_asked(tmp_path):
    choice = _choice(tmp_path)
    sha = package_registry().checkpoints[(ID, "causal")].sha256
    runs = tmp_path / "runs"
    _run(runs, f"{ID}/causal/seed0", sha, done=True)
    dest = _dest(tmp_path)
    pretrained = dest["pretrained"]
    assert install([choice], [runs], **dest)[0].startswith(f"kept {ID} causal")
    assert install([choice], [runs], dry_run=True, replace_used=True, **dest) == [
        f"would install {ID} causal"
    ]
    assert not pretrained.exists()
    assert install([choice], [runs], replace_used=True, **dest) == [f"installed {ID} causal"]
    for p in checkpoint_paths(choice.refit):
        assert (pretrained / ID / f"causal{p.suffix}").read_bytes() == p.read_bytes()
    entry = load_registry(dest["registry"]).checkpoints[(ID, "causal")]  # rewritten from them
    assert entry.sha256 == sha256_file(pretrained / ID / "causal.safetensors")
    loser = _choice(tmp_path / "2", replace=False)
    assert install([loser], [runs], replace_used=True, **_dest(tmp_path / "2")) == []


def test_the_registry_section_is_rewritten_from_the_files_and_the_head_kept(tmp_path):
    pretrained = tmp_path / "pretrained"
    src = package_registry().checkpoints[(ID, "trex")].path
    for p in checkpoint_paths(src):
        (pretrained / ID).mkdir(parents=True, exist_ok=True)
        shutil.copy2(p, pretrained / ID / f"trex{p.suffix}")
    registry = tmp_path / "registry.yaml"
    head = (PACKAGE_DIR / "registry.yaml").read_text().split("\ncheckpoints:")[0]
    registry.write_text(head + "\ncheckpoints: {}\n")
    entries = write_package_registry(pretrained, registry)
    assert registry.read_text().startswith(head + "\ncheckpoints:")
    weights = pretrained / ID / "trex.safetensors"
    assert entries == {ID: {"trex": {
        "path": f"pretrained/{ID}/trex.safetensors",
        "sha256": sha256_file(weights),
        "metadata_sha256": sha256_file(weights.with_suffix(".json")),
    }}}  # fmt: skip
    assert load_registry(registry).tasks == package_registry().tasks


def test_cli_on_refits_with_no_winner_writes_nothing(tmp_path, capsys):
    choice = _choice(tmp_path)  # the incumbent itself: not a higher Spearman, so no winner
    before = (PACKAGE_DIR / "registry.yaml").read_text()
    assert main([str(choice.refit.parents[1]), "--data", "sample", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "- no winner" in out and ID in out
    assert (PACKAGE_DIR / "registry.yaml").read_text() == before
    assert load_checkpoint(choice.refit).metadata.env_id == ID


def test_cli_refuses_an_empty_refit_dir(tmp_path, capsys):
    assert main([str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no refits under" in err


@pytest.mark.parametrize("flag", ["--max-states", "--data"])
def test_cli_bad_flags_are_one_line(tmp_path, capsys, flag):
    with pytest.raises(SystemExit) as e:
        main([str(tmp_path), flag, "bogus"])
    assert e.value.code == 2 and capsys.readouterr().err.count("error:") == 1


def test_rewriting_the_package_registry_from_its_own_files_changes_nothing(tmp_path):
    registry = tmp_path / "registry.yaml"
    shutil.copy2(PACKAGE_DIR / "registry.yaml", registry)
    write_package_registry(PACKAGE_DIR / "pretrained", registry)
    assert registry.read_text() == (PACKAGE_DIR / "registry.yaml").read_text()


def test_the_arms_that_load_a_checkpoint():
    assert arms_loading("causal") == {"causal", "constant", "causal-invariant"}
    assert arms_loading("cql") == {"cql"}


PLAN = """\
name: evidence
env: ConfoundedHopper-v5-mask2
budget_steps: 1000
eval_every: 100
arms: {none: 2, constant: 2}
primary: {comparison: constant - none, metric: auc, alternative: greater, alpha: 0.05}
"""


def test_a_plan_whose_planned_runs_are_not_all_finished_keeps_its_potential(tmp_path):
    plans, runs = tmp_path / "plans", tmp_path / "runs"
    plans.mkdir()
    (plans / "plan_evidence.yaml").write_text(PLAN)
    (plans / "plan_other.yaml").write_text("not: a plan\n")  # skipped: not a summarize plan
    sha = package_registry().checkpoints[(ID, "causal")].sha256
    _run(runs, f"{ID}/constant/seed0", sha, done=True)  # seed 1 not started (a later stage)
    pilot = _run(tmp_path / "pilot", f"{ID}/constant/seed1", sha, done=True)
    (pilot / "done.json").write_text(json.dumps({"timesteps": 500}))  # a smaller budget
    runs = [runs, tmp_path / "pilot"]
    lines = plans_open(ID, "causal", runs, plans)
    assert lines == [
        "used by plan evidence (plan_evidence.yaml): 1 of its planned constant runs are not "
        "finished (a later stage may still start them); pass --plan-ended evidence once its "
        "verdict is final"
    ]
    assert plans_open(ID, "cql", runs, plans) == []  # no arm loads CQL's checkpoint
    assert plans_open("ConfoundedHopper-v5-mask3", "causal", runs, plans) == []
    assert plans_open(ID, "causal", runs, plans, ended=["evidence"]) == []
    dest = {**_dest(tmp_path), "plans": plans}
    kept = install([_choice(tmp_path)], runs, replace_used=True, **dest)
    assert kept == [f"kept {ID} causal: the packaged one is {lines[0]}"]
    short = _run(runs[0], f"{ID}/constant/seed1", sha, done=True)
    (short / "done.json").write_text('{"timesteps": 999}')
    assert len(plans_open(ID, "causal", runs, plans)) == 1  # short of the plan's 1000
    (short / "done.json").write_text("{damaged")  # reads as unfinished: still kept out
    assert len(plans_open(ID, "causal", runs, plans)) == 1
    (pilot / "done.json").write_text('{"timesteps": 2000}')
    (pilot / "config.json").write_text(json.dumps({"eval_every": 50}))  # evaluated otherwise
    assert len(plans_open(ID, "causal", runs, plans)) == 1  # so not one of the plan's
    (runs[0] / ID / "constant" / "seed1" / "done.json").write_text('{"timesteps": 1000}')
    assert plans_open(ID, "causal", runs, plans) == []
