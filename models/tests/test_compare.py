"""emoe.compare: paired bootstrap differences of two planners on the same scenarios."""

import json

from emoe.compare import compare, scores


def _result(tmp_path, name, planner, values):
    records = [
        {"planner": planner, "scenario_id": f"s{i}", "scene_type": "straight" if i % 2 else "u_turn", "report": {"score": v}}
        for i, v in enumerate(values)
    ]
    path = tmp_path / name
    path.write_text(json.dumps({"records": records}))
    return str(path)


def test_a_constant_gap_has_a_tight_interval(tmp_path):
    a = scores(_result(tmp_path, "a.json", "x", [0.9, 0.8, 0.7, 0.6]), "x")
    b = scores(_result(tmp_path, "b.json", "y", [0.8, 0.7, 0.6, 0.5]), "y")
    overall = compare(a, b, resamples=200, seed=1)[-1]
    assert overall["scene_type"] == "overall" and overall["n"] == 4
    assert abs(overall["diff"] - 10.0) < 1e-9
    assert abs(overall["ci95"][0] - 10.0) < 1e-9 and abs(overall["ci95"][1] - 10.0) < 1e-9


def test_only_shared_scenarios_are_paired(tmp_path):
    a = scores(_result(tmp_path, "a.json", "x", [1.0, 0.0, 1.0]), "x")
    b = scores(_result(tmp_path, "b.json", "y", [0.0, 0.0]), "y")
    rows = {r["scene_type"]: r for r in compare(a, b, resamples=100, seed=0)}
    assert rows["overall"]["n"] == 2
    assert rows["u_turn"]["diff"] == 100.0 and rows["straight"]["diff"] == 0.0
