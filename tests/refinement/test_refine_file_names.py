"""Trial files are named from a safe slug plus a hash, never from the scenario's name as written."""

from __future__ import annotations

import pytest
import yaml
from typer.testing import CliRunner

from afsp.cli.main import app as cli
from afsp.planning.refinement.tools import ArtifactStore
from afsp.safe_names import SAFE_STEM, file_stem
from afsp.scenario import builtin_yaml

HOSTILE_NAMES = ["../../escaped", "/tmp/afsp-absolute", "..", ".hidden", "a/b\\c", "nul\x00byte", "line\nbreak",
                 "x" * 120]


@pytest.mark.parametrize("name", HOSTILE_NAMES)
def test_refine_writes_its_trials_inside_the_trials_folder(tmp_path, name):
    scenario = yaml.safe_load(builtin_yaml("paper-s1")) | {"name": name}
    source = tmp_path / "in" / "scene.yaml"
    source.parent.mkdir()
    source.write_text(yaml.safe_dump(scenario), encoding="utf-8")
    work = tmp_path / "work"
    trials = work / "deep" / "trials"
    result = CliRunner().invoke(cli, ["refine", "-s", str(source), "--no-memory", "--artifacts", str(trials),
                                      "--max-retries", "1", "--json"])
    assert result.exit_code == 0, result.output
    written = sorted(p for p in tmp_path.rglob("*") if p.is_file() and p != source)
    assert written and all(p.parent == trials for p in written), written
    assert all(SAFE_STEM.fullmatch(p.stem) for p in written)


def test_names_that_slug_alike_get_different_files():
    store = ArtifactStore()
    assert store.put("a/b-t1", {"v": 1}, "k") != store.put("a.b-t1", {"v": 1}, "k")
    assert file_stem("paper-s1") == "paper-s1"  # an already safe name keeps its form
    assert file_stem("../x") != file_stem("./x") and SAFE_STEM.fullmatch(file_stem("../x"))


def test_an_artifact_id_that_is_a_path_is_not_read(tmp_path):
    (tmp_path / "secret.json").write_text("{}", encoding="utf-8")
    store = ArtifactStore(tmp_path / "trials")
    with pytest.raises(KeyError, match="not an artifact id"):
        store.get("../secret")
