"""`loki run` end to end on a tiny dataset: the report agrees with results.json; stages resume."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from loki_gym.run import RunConfig, run
from skills.saving import SavedFileError


def test_quick_run_report_agrees_and_resumes(discovery_dataset, tmp_path, capsys, monkeypatch):
    config = RunConfig(dataset_id=discovery_dataset, out=str(tmp_path / "run"), quick=True, episodes=1)
    first = run(config, progress=False)
    out = tmp_path / "run"
    report_dir = out / "report"
    results = json.loads((report_dir / "results.json").read_text())
    report = (report_dir / "report.md").read_text()
    loki = results["evaluation"]["segmentation"]["rows"]["LOKI (stages 1-2)"]
    assert f"| LOKI (stages 1-2) | {loki['f1_4']:.3f} |" in report
    mse = results["evaluation"]["policies"]["table"]["LOKI-O"]["average"]
    assert "| LOKI-O | " in report and f"{mse[0]:.2f} +- {mse[1]:.2f}" in report
    # the library's own figures: what it is compared with is a benchmark's, and the report says so
    assert results["evaluation"]["policies"]["loki_o_over_flat_bc"] is None
    assert "flat BC, LOKI-E, OPAL-style, DADS-style" in report and "benchmarks/stage3_scores.py" in report
    assert not any("flat BC" in name for name in results["closed_loop"]["rows"])
    assert (
        f"{results['evaluation']['names']['agree']} of {results['evaluation']['names']['of']} agree" in report
    )
    for name, row in results["closed_loop"]["rows"].items():
        if "all" in row:
            assert f"| {name} | {100 * row['all']:.1f}% |" in report
    assert (report_dir / "recording.rrd").stat().st_size > 0
    assert (report_dir / "figures" / "fig5_pca.png").is_file()
    assert sorted(p.name for p in out.iterdir()) == ["discovery", "report", "stages"]  # nothing left over
    assert (out / "discovery" / "library" / "manifest.json").is_file()
    from skills.references import PolicyReferences

    references = PolicyReferences.load(out / "discovery" / "references")
    assert (references.flat_bc, references.embedding_policy, references.paper_policy) == (None, None, None)
    capsys.readouterr()

    again = run(config, progress=False)
    printed = capsys.readouterr().out
    assert printed.count("reused (inputs unchanged;") == 4  # demonstrations, library, evaluation, loop
    assert again["evaluation"] == first["evaluation"] and again["closed_loop"] == first["closed_loop"]

    # killed while writing the report: the previous report stays whole, nothing is left over
    import loki_gym.viz.dataset_view as view

    def report_files() -> dict:
        return {p.relative_to(out): p.read_bytes() for p in report_dir.rglob("*") if p.is_file()}

    def killed(dataset_id, episode, target, discovery):
        Path(target).write_bytes(b"half a recording")
        raise KeyboardInterrupt

    before = report_files()
    with monkeypatch.context() as patch:
        patch.setattr(view, "record_episode", killed)
        with pytest.raises(KeyboardInterrupt):
            run(config, progress=False)
    assert report_files() == before
    assert sorted(p.name for p in out.iterdir()) == ["discovery", "report", "stages"]

    # a stamp is trusted only when readable and with its output still there
    (out / "stages" / "demonstrations.json").write_text('{"inputs": "12')
    (out / "discovery" / "segments.json").unlink()
    capsys.readouterr()
    run(config, progress=False)
    printed = capsys.readouterr().out
    assert "[library] its output is missing or changed since it ran: running it again" in printed
    assert "demonstrations.json: not valid JSON" in printed and "running the stage again" in printed
    assert printed.count("reused (inputs unchanged;") == 2  # the same library: evaluation and loop
    assert (out / "discovery" / "segments.json").is_file()

    from loki_gym.cli import main

    argv = [
        "run",
        "--dataset-id",
        discovery_dataset,
        "--quick",
        "--episodes",
        "1",
        "--out",
        str(out),
        "--quiet",
    ]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert (
        f"report {report_dir / 'report.md'}" in captured.out
        and "reused (inputs unchanged; it took" in captured.out
    )
    assert (report_dir / "report.md").stat().st_mode & 0o777 == 0o777 & ~_umask()


def _umask() -> int:
    import os

    mask = os.umask(0)
    os.umask(mask)
    return mask | 0o111  # files are written without the execute bits


def test_a_run_refuses_a_folder_it_did_not_write(tmp_path):
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "todo.txt").write_text("mine")
    with pytest.raises(SavedFileError, match="holds todo.txt but no stages"):
        run(RunConfig(dataset_id="loki/none-v0", out=str(notes)), progress=False)
    assert sorted(p.name for p in notes.iterdir()) == ["todo.txt"]


def test_a_dataset_is_reused_only_for_the_config_that_wrote_it(discovery_dataset, monkeypatch):
    from loki_gym.data import generate
    from loki_gym.run import _dataset_matches

    wrote = generate.GenerateConfig(
        tasks=("light switch,slide cabinet", "light switch,bottom burner"),
        episodes=3,
        seed=3,
        dataset_id=discovery_dataset,
    )
    assert _dataset_matches(discovery_dataset, wrote)
    for other in ({"seed": 4}, {"episodes": 4}, {"tasks": ("light switch,slide cabinet",)}):
        assert not _dataset_matches(discovery_dataset, dataclasses.replace(wrote, **other))
    # ... and only by the experts that recorded it
    monkeypatch.setattr(generate, "EXPERTS_REVISION", generate.EXPERTS_REVISION + 1)
    assert not _dataset_matches(discovery_dataset, wrote)
