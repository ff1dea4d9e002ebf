"""emoe.tables: the paper-style tables from eval-planners and emoe.evaluate outputs."""

from emoe.tables import table_ii, table_v


def _result(planner: str, score: float, ci: tuple[float, float]) -> dict:
    row = {
        "planner": planner,
        "scene_type": "overall",
        "count": 140,
        "score": score,
        "score_ci95": list(ci),
        "no_at_fault_collisions": 95.0,
        "drivable_area_compliance": 99.0,
        "progress": 80.0,
    }
    return {"summary": {"rows": [row]}}


def test_table_ii_gives_each_score_its_interval():
    text = table_ii(_result("pdm_closed", 88.75, (71.2, 100.0)), _result("pdm_closed", 80.51, (77.1, 83.8)))
    assert "| PDM-Closed-style | 80.51 (77.1-83.8) | 88.75 (71.2-100.0) |" in text


def test_table_v_pairs_each_variant_with_its_equal_budget_run():
    open_loop = {
        "split": "test",
        "samples": 10,
        "runs": {
            "abl-no_emoe": {"ade_m": 1.0, "fde_m": 2.0, "miss_rate_2m": 0.5, "router_accuracy": 0.9, "prediction_ade_m": 3.0},
            "release": {"ade_m": 0.5, "fde_m": 1.0, "miss_rate_2m": 0.2, "router_accuracy": 0.95, "prediction_ade_m": 2.0},
        },
    }
    full, variant = _result("emoe_top1", 72.0, (67.0, 77.0)), _result("emoe_top1", 70.0, (65.0, 75.0))
    for res, score in ((full, 0.72), (variant, 0.70)):
        res["records"] = [{"planner": "emoe_top1", "scenario_id": "a", "scene_type": "straight", "report": {"score": score}}]
    text = table_v({"full": full, "no_emoe": variant}, open_loop)
    row = next(line for line in text.splitlines() if line.startswith("| w/o EMoE"))
    assert "70.00 (65.0-75.0) | +2.00 (+2.00..+2.00)" in row and "| 1.000 | 2.000 |" in row
    assert "Costs >= 0.5 points: w/o EMoE" in text
    # a run that is no equal-budget variant is listed as open loop only
    assert any(line.startswith("| *release: the deployed model") for line in text.splitlines())
