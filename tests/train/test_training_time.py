"""The wall time a run's metrics.csv records, over resumed sittings."""

from ddfho.train import CSV_FIELDS, training_time


def test_sittings_are_summed_and_later_steps_left_out(tmp_path):
    rows = [(1, "train", 10.0), (2, "train", 20.0), (2, "val", 21.0),  # sitting 1 (stopped after step 2)
            (3, "train", 5.0), (4, "train", 9.0), (5, "train", 14.0)]  # sitting 2: the clock starts again
    lines = [",".join(CSV_FIELDS)]
    for step, split, seconds in rows:
        values = {"step": step, "epoch": 0, "split": split, "loss": 1.0, "seconds": seconds}
        lines.append(",".join(str(values.get(k, "")) for k in CSV_FIELDS))
    path = tmp_path / "metrics.csv"
    path.write_text("\n".join(lines) + "\n")
    assert training_time(path) == (20.0 + 14.0, 2)
    assert training_time(path, until_step=4) == (20.0 + 9.0, 2)
    assert training_time(path, until_step=2) == (20.0, 1)
