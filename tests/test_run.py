"""`loki run` end to end on a tiny dataset: the report agrees with results.json; stages resume."""

from __future__ import annotations

import json

from loki_gym.run import RunConfig, run


def test_quick_run_report_agrees_and_resumes(discovery_dataset, tmp_path, capsys):
    config = RunConfig(dataset_id=discovery_dataset, out=str(tmp_path / "run"), quick=True, episodes=1)
    first = run(config, progress=False)
    out = tmp_path / "run"
    results = json.loads((out / "results.json").read_text())
    report = (out / "report.md").read_text()
    loki = results["evaluation"]["segmentation"]["rows"]["LOKI (stages 1-2)"]
    assert f"| LOKI (stages 1-2) | {loki['f1_4']:.3f} |" in report
    ratio = results["evaluation"]["policies"]["loki_o_over_flat_bc"]
    assert f"LOKI-O / flat BC = {ratio:.2f}" in report
    assert (
        f"{results['evaluation']['names']['agree']} of {results['evaluation']['names']['of']} agree" in report
    )
    for name, row in results["closed_loop"]["rows"].items():
        if "all" in row:
            assert f"| {name} | {100 * row['all']:.1f}% |" in report
    assert (out / "recording.rrd").stat().st_size > 0 and (out / "figures" / "fig5_pca.png").is_file()
    assert (out / "discovery" / "library" / "manifest.json").is_file()
    capsys.readouterr()

    again = run(config, progress=False)
    printed = capsys.readouterr().out
    assert printed.count("reused (inputs unchanged)") == 4  # demonstrations, library, evaluation, loop
    assert again["evaluation"] == first["evaluation"] and again["closed_loop"] == first["closed_loop"]
