"""Installing refits: winners only, never under a run that trained on the old potential."""

from __future__ import annotations

import json
import shutil

import pytest

from confounded_envs.checkpoints import checkpoint_paths, load_checkpoint, sha256_file
from confounded_envs.registry import PACKAGE_DIR, load_registry, package_registry
from potentials.install_refits import (
    RunUse,
    blocked_by,
    install,
    main,
    runs_using,
    write_package_registry,
)
from potentials.replacement import Choice, Judged

ID = "ConfoundedHopper-v5-mask2"


def _run(root, name, sha, done=False, eval_csv=True):
    run = root / name
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"applied": {"potential_sha256": sha}}))
    if eval_csv:
        (run / "eval.csv").write_text("timesteps,mean_return\n")
    if done:
        (run / "done.json").write_text(json.dumps({"timesteps": 10}))
    return run


def test_runs_using_finds_the_runs_of_a_potential_and_whether_they_finished(tmp_path):
    a = _run(tmp_path, "x/causal/seed0", "aaa")
    b = _run(tmp_path, "x/constant/seed1", "aaa", done=True)
    _run(tmp_path, "x/causal/seed2", "bbb")  # another potential
    _run(tmp_path, "fit.run", "aaa", eval_csv=False)  # not a run folder
    (tmp_path / "damaged").mkdir()
    (tmp_path / "damaged" / "config.json").write_text("{not json")
    (tmp_path / "damaged" / "eval.csv").write_text("")
    uses = runs_using("aaa", [tmp_path, tmp_path / "missing"])
    assert uses == [RunUse(a, False), RunUse(b, True)]


def test_an_unfinished_run_always_blocks_and_a_finished_one_until_asked():
    r = "r/seed0"
    assert "unfinished run" in blocked_by([RunUse(r, False)], replace_used=True)  # type: ignore[arg-type]
    finished = [RunUse(r, True)]  # type: ignore[arg-type]
    assert "--replace-used" in blocked_by(finished, replace_used=False)
    assert blocked_by(finished, replace_used=True) is None
    assert blocked_by([], replace_used=False) is None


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
    lines = install([choice], [runs], replace_used=True, pretrained=pretrained)
    assert lines == [f"kept {ID} causal: the packaged one is the potential of 1 unfinished run "
                     f"({runs / ID / 'constant' / 'seed0'}): a run must end on the potential it "
                     "began with"]  # fmt: skip
    assert not pretrained.exists()


def test_install_copies_a_winner_once_its_runs_are_done_and_asked(tmp_path):
    choice = _choice(tmp_path)
    sha = package_registry().checkpoints[(ID, "causal")].sha256
    runs = tmp_path / "runs"
    _run(runs, f"{ID}/causal/seed0", sha, done=True)
    pretrained = tmp_path / "pretrained"
    assert install([choice], [runs], pretrained=pretrained)[0].startswith(f"kept {ID} causal")
    assert install([choice], [runs], dry_run=True, replace_used=True, pretrained=pretrained) == [
        f"would install {ID} causal"
    ]
    assert not pretrained.exists()
    assert install([choice], [runs], replace_used=True, pretrained=pretrained) == [
        f"installed {ID} causal"
    ]
    for p in checkpoint_paths(choice.refit):
        assert (pretrained / ID / f"causal{p.suffix}").read_bytes() == p.read_bytes()
    loser = _choice(tmp_path / "2", replace=False)
    assert install([loser], [runs], replace_used=True, pretrained=tmp_path / "p2") == []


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
