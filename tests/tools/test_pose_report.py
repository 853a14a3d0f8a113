"""README tables are built from checkpoints and eval JSONs, not typed by hand."""
import json

from tools.pose_report import _budget, rigid_means, rows, train_stats


def test_rows_come_from_the_checkpoint_stats_and_the_eval_json(tmp_path):
    metrics = {"rot_err_deg_median": 1.25, "trans_err_cm_mean": 0.375, "acc_5deg2cm": 99.5, "acc_5deg5cm": 99.75,
               "acc_10deg2cm": 100.0, "acc_10deg5cm": 100.0, "size_err_cm_mean": 1.0}
    (tmp_path / "can.eval.json").write_text(json.dumps({"estimator": "flow6d", "metrics": metrics, "latency_ms": {"total": 9.5},
                                                        "parts": [{"name": "body"}], "joints": []}))
    laptop = {"estimator": "flow6d", "metrics": metrics, "latency_ms": {"total": 12.0},
              "parts": [{"rot_err_deg_mean": 3.0, "trans_err_norm_mean": 0.04}, {"rot_err_deg_mean": 4.5, "trans_err_norm_mean": 0.05}],
              "joints": [{"state_err_mean": 0.1, "state_unit": "rad"}]}
    (tmp_path / "nonexistent-checkpoint.eval.json").write_text(json.dumps(laptop))
    rigid, artic = rows(["can", "nonexistent-checkpoint", "missing"], tmp_path)
    assert len(rigid) == 1 and not artic  # no checkpoint, no row
    assert rigid[0].startswith(f"| can.pt | flow6d | 1 | {_budget(train_stats('can'))} |") and "| 99.5 | 99.8 | 100.0 | 100.0 | 1.00 | 9.5 |" in rigid[0]
    means = rigid_means(["can", "nonexistent-checkpoint"], tmp_path)
    assert means == {"flow6d": {"acc_10deg5cm": 100.0, "acc_5deg2cm": 99.5, "categories": 1}}


def test_compare_rows_put_the_tags_side_by_side(tmp_path):
    import json

    from tools.pose_report import compare_rows

    for tag, acc in ((".h1", 91.5), (".h3", 96.25)):
        rep = {"estimator": "flow6d", "hypotheses": int(tag[2:]),
               "metrics": {"acc_5deg2cm": acc, "rot_err_deg_mean": 2.0, "trans_err_cm_mean": 0.5}}
        (tmp_path / f"can{tag}.eval.json").write_text(json.dumps(rep))
    rows = compare_rows(["can", "missing"], tmp_path, [".h1", ".h3"])
    assert rows == ["| can.pt | flow6d | 91.5 / 96.2 | 2.00 / 2.00 | 0.50 / 0.50 |"]
    assert compare_rows(["can"], tmp_path, [".h1", ".h5"]) == []  # a tag without its report: no row


def test_tail_rows_show_the_worst_errors_and_skip_reports_without_them(tmp_path):
    from tools.pose_report import tail_rows

    m = {"acc_5deg2cm": 100.0, "rot_err_deg_p99": 0.25, "rot_err_deg_max": 0.5, "trans_err_cm_p99": 0.75, "trans_err_cm_max": 1.125}
    (tmp_path / "can.test2k.eval.json").write_text(json.dumps({"estimator": "flow6d", "hypotheses": 3, "num_samples": 2000,
                                                               "metrics": m}))
    (tmp_path / "box.test2k.eval.json").write_text(json.dumps({"estimator": "flow6d", "num_samples": 400,
                                                               "metrics": {"acc_5deg2cm": 99.0}}))  # an older report
    assert tail_rows(["can", "box", "missing"], tmp_path, ".test2k") == [
        "| can.pt | flow6d | 3 | 2000 | 100.0 | 0.25 / 0.50 | 0.75 / 1.12 |"]


def test_a_fine_tuned_checkpoint_shows_both_budgets():
    from tools.pose_report import _budget

    assert _budget({"steps": 686, "elapsed_s": 1200.5}) == "686 | 20"
    assert _budget({"steps": 563, "elapsed_s": 481.0, "init_steps": 686, "init_elapsed_s": 1200.5}) == "686 + 563 | 20 + 8"


def test_hard_tables_come_from_the_evaluation_jsons(tmp_path):
    from tools.pose_report import hard_rows

    def rep(cat, est, acc, top):
        return {"category": cat, "estimator": est, "num_samples": 10, "parts": [{}],
                "metrics": {"acc_5deg2cm": acc, "acc_10deg5cm": acc + 10},
                "by_rest_pose": {"toppled": {"num_samples": 4, "acc_5deg2cm": top, "acc_10deg5cm": top + 5}},
                "by_visibility": {">=0.9": {"acc_5deg2cm": acc + 1}}}

    (tmp_path / "can.hard.eval.json").write_text(json.dumps(rep("can", "flow6d", 60.0, 40.0)))
    (tmp_path / "box.hard.eval.json").write_text(json.dumps(rep("box", "flow6d", 80.0, 50.0)))
    (tmp_path / "can.edge.eval.json").write_text(json.dumps({"metrics": {"acc_5deg2cm": 70.0, "acc_10deg5cm": 90.0}}))
    rows, columns = hard_rows(tmp_path)
    (tmp_path / "box.single.eval.json").write_text(json.dumps({"metrics": {"acc_5deg2cm": 99.0, "acc_10deg5cm": 100.0}}))
    rows, columns = hard_rows(tmp_path)
    assert len(rows) == 2 and "| can | flow6d | 10 | 60.0 | 70.0 | 4 | 40.0 | 45.0 | 61.0 / - / - | 70.0 / 90.0 | - | - |" in rows
    assert rows[0].endswith("| - | - | 99.0 |")  # box: no perturbation runs, its single-object test set
    assert columns["flow6d"]["hard 5deg2cm"] == [80.0, 60.0] and columns["flow6d"]["edge 5deg2cm"] == [70.0]
    assert columns["flow6d"]["single 5deg2cm"] == [99.0]


def test_part_tables_list_every_part_and_joint_of_articulated_reports(tmp_path):
    from tools.pose_report import part_rows

    def rep(acc, lid_err):
        return {"category": "laptop", "estimator": "flow6d", "metrics": {"acc_5deg2cm": acc, "acc_10deg5cm": acc + 5},
                "parts": [{"name": "base", "rot_err_deg_mean": 2.0}, {"name": "lid", "rot_err_deg_mean": lid_err}],
                "joints": [{"name": "hinge", "state_err_mean": 0.05, "state_unit": "rad"}]}

    (tmp_path / "laptop.hard.eval.json").write_text(json.dumps(rep(50.0, 6.5)))
    (tmp_path / "laptop.stray.eval.json").write_text(json.dumps(rep(80.0, 3.0)))
    (tmp_path / "can.hard.eval.json").write_text(json.dumps({"category": "can", "parts": [{}], "metrics": {}}))
    assert part_rows(tmp_path) == [
        "| laptop | flow6d | hard | 50.0 / 55.0 | base 2.0, lid 6.5 | hinge 0.050 rad |",
        "| laptop | flow6d | stray | 80.0 / 85.0 | base 2.0, lid 3.0 | hinge 0.050 rad |"]
