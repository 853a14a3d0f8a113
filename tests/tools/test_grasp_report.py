"""The README benchmark table is built from benchmark JSONs."""
from grasping.benchmark import summarize
from tools.grasp_report import table


def _summary(estimator, outcomes):
    lines = [{"category": c, "index": i, "success": ok, "reason": None if ok else "slip", "task": task}
             for c, task, oks in outcomes for i, ok in enumerate(oks)]
    return summarize(lines, [c for c, _, _ in outcomes], estimator)


def test_table_puts_estimators_side_by_side_with_task_means():
    a = _summary("flow6d", [("can", "pick", [True, False]), ("drawer", "open", [True, True])])
    b = _summary("oracle", [("can", "pick", [True, True])])
    rows = table([a, b]).splitlines()
    assert rows[0].startswith("| category | task | flow6d: successes")
    can = next(r for r in rows if r.startswith("| can |"))
    assert "1/2 (50 %" in can and "slip 1" in can and "2/2 (100 %" in can
    drawer = next(r for r in rows if r.startswith("| drawer |"))
    assert drawer.endswith("- | - |")  # oracle did not run the drawer
    assert "| **open mean** | | 100.0 % over 1 |" in table([a, b])


def test_update_replaces_the_rerun_categories_of_the_same_estimator():
    from tools.grasp_report import apply_updates

    base = _summary("flow6d", [("can", "pick", [True, True]), ("drawer", "open", [False, False])])
    rerun = _summary("flow6d", [("drawer", "open", [True, False])])
    merged = apply_updates([base], [rerun])
    text = table(merged)
    drawer = next(r for r in text.splitlines() if r.startswith("| drawer |"))
    can = next(r for r in text.splitlines() if r.startswith("| can |"))
    assert "1/2 † (50 %" in drawer and "†" not in can
    assert "| **open mean** | | 50.0 % over 1 |" in text
    assert base["per_category"]["drawer"]["successes"] == 0  # the inputs are left as they were
