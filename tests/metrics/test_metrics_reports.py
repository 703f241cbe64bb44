"""Reports: per-category means, Markdown rows, PNG, JSON round trip, atomic writes."""

import json
import math

import numpy as np
import pytest
from PIL import Image

from ddfho import reports
from ddfho.errors import DdfhoError
from ddfho.reports import PAPER_OBMAN, compare_methods, summarise, write_report


def results():
    return [
        {"category": "bottle", "id": "a", "f@5mm": 0.4, "f@10mm": 0.6, "cd_x1e4": 1.0, "n_pred": 100},
        {"category": "bottle", "id": "b", "f@5mm": 0.6, "f@10mm": 0.8, "cd_x1e4": 3.0, "n_pred": 100},
        {"category": "bowl", "id": "c", "f@5mm": 0.9, "f@10mm": 1.0, "cd_x1e4": 0.5, "n_pred": 100},
        {"category": "bowl", "id": "d", "f@5mm": 0.0, "f@10mm": 0.0, "cd_x1e4": math.inf, "n_pred": 0},
    ]


def test_summary_means_per_category_and_overall():
    s = summarise(results())
    assert s["count"] == 4 and set(s["metrics"]) == {"f@5mm", "f@10mm", "cd_x1e4"}
    b = s["per_category"]["bottle"]
    assert b["count"] == 2 and b["f@5mm"] == pytest.approx(0.5) and b["cd_x1e4"] == pytest.approx(2.0)
    w = s["per_category"]["bowl"]
    assert w["f@5mm"] == pytest.approx(0.45)  # the empty prediction's F = 0 counts
    assert w["cd_x1e4"] == pytest.approx(0.5) and w["n_cd_inf"] == 1  # its inf CD does not
    o = s["overall"]
    assert o["f@10mm"] == pytest.approx(0.6) and o["cd_x1e4"] == pytest.approx(1.5) and o["n_cd_inf"] == 1
    assert "n_pred" not in o


def test_summarise_rejects_nothing():
    with pytest.raises(DdfhoError):
        summarise([])


def test_markdown_has_rows_and_paper_figures(tmp_path):
    s = summarise(results())
    sdf = summarise([dict(r, **{"f@5mm": 0.1}) for r in results()])
    paths = write_report(tmp_path, s, title="ObMan test", methods={"SDF": sdf}, name="DDF-HO")
    md = paths["md"].read_text()
    assert md.startswith("# ObMan test")
    assert "| **overall** | 0.475 | 0.600 | 1.500 | 4 |" in md
    assert "| bottle | 0.500 | 0.700 | 2.000 | 2 |" in md
    assert "| bowl | 0.450 | 0.500 | 0.500 | 2 |" in md
    assert "| DDF-HO (paper) | 0.550 | 0.670 | 0.140 |" in md
    assert "| IHOI (paper) | 0.420 | 0.630 | 1.020 |" in md
    assert "| SDF | 0.100 |" in md
    assert "empty prediction" in md
    table = compare_methods({"DDF-HO": s, "SDF": sdf})
    assert "DDF-HO F-5" in table and "SDF F-10" in table


def test_png_written_and_decodable(tmp_path):
    s = summarise(results())
    paths = write_report(tmp_path, s, methods={"SDF": s}, name="DDF-HO")
    with Image.open(paths["png"]) as im:
        im.load()
        assert im.format == "PNG" and im.size[0] >= 480
        arr = np.asarray(im.convert("RGB"))
    assert (arr != 255).any()  # something was drawn


def test_json_round_trip(tmp_path):
    s = summarise(results())
    paths = write_report(tmp_path, s, title="T")
    data = json.loads(paths["json"].read_text())
    assert data["title"] == "T" and data["paper_obman"] == PAPER_OBMAN
    back = data["summary"]
    assert back["per_category"]["bottle"]["f@5mm"] == pytest.approx(0.5)
    assert back["overall"]["count"] == 4 and back["overall"]["n_cd_inf"] == 1
    # strict JSON: no NaN / Infinity tokens
    assert "Infinity" not in paths["json"].read_text() and "NaN" not in paths["json"].read_text()


def test_all_empty_category_writes_null_not_nan(tmp_path):
    s = summarise([{"category": "knife", "f@5mm": 0.0, "f@10mm": 0.0, "cd_x1e4": math.inf}])
    assert math.isnan(s["overall"]["cd_x1e4"])
    paths = write_report(tmp_path, s)
    assert json.loads(paths["json"].read_text())["summary"]["overall"]["cd_x1e4"] is None
    assert "| **overall** | 0.000 | 0.000 | – | 1 |" in paths["md"].read_text()


def test_failure_leaves_no_partial_files(tmp_path, monkeypatch):
    s = summarise(results())

    def boom(*a, **k):
        raise RuntimeError("chart failed")

    monkeypatch.setattr(reports, "render_chart", boom)
    with pytest.raises(RuntimeError):
        write_report(tmp_path / "out", s)
    assert not (tmp_path / "out").exists() or list((tmp_path / "out").iterdir()) == []


def test_interrupted_write_keeps_old_file_and_no_temp(tmp_path, monkeypatch):
    s = summarise(results())
    paths = write_report(tmp_path, s, title="first")
    old = paths["md"].read_text()
    from pathlib import Path

    real = Path.write_bytes

    def failing(self, data):
        if self.suffix == ".md":
            real(self, data[:5])  # half-written temp file
            raise OSError("disk full")
        return real(self, data)

    monkeypatch.setattr(Path, "write_bytes", failing)
    with pytest.raises(OSError):
        write_report(tmp_path, s, title="second")
    assert paths["md"].read_text() == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.json", "report.md", "report.png"]


def test_bad_summary_and_duplicate_name(tmp_path):
    with pytest.raises(DdfhoError, match="summarise"):
        write_report(tmp_path, {"x": 1})
    s = summarise(results())
    with pytest.raises(DdfhoError, match="twice"):
        write_report(tmp_path, s, methods={"ours": s})
