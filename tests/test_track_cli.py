"""The command lines of track, reproduce and montecarlo (cli/): outputs, JSON, exit statuses."""

from __future__ import annotations

import json

import pytest

import pipeline
from ident.log_files import read_log


@pytest.fixture(autouse=True)
def steps(monkeypatch):
    """The steps of this issue, whether or not pipeline.py lists them yet."""
    monkeypatch.setattr(pipeline, "STEPS", tuple(dict.fromkeys(pipeline.STEPS + ("track", "reproduce", "montecarlo"))))


def test_track_writes_the_run_log_and_plot_and_prints_Ip_with_the_papers_value(tmp_path, capsys):
    out = tmp_path / "run.parquet"
    assert pipeline.main(["track", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Ip = 0.0033" in text and "m^2" in text and "the paper: 0.00285276" in text
    assert (tmp_path / "run.xz.png").stat().st_size > 10_000
    assert read_log(out).metadata["summary"]["controller"] == "MFCS paper T=3"
    # an existing output is refused (status 2) and left alone
    assert pipeline.main(["track", "-o", str(out), "--no-mfcs"]) == 2
    assert "already exists" in capsys.readouterr().err


def test_track_json_is_the_summary_only(tmp_path, capsys):
    assert pipeline.main(["track", "--no-mfcs", "--plant", "urdf", "--noise", "-o", str(tmp_path / "r.csv"),
                          "--no-plot", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    for key in ("Ip", "task_error_rms_m", "task_error_max_m", "input_peak_V", "chattering_V", "saturated",
                "diverged"):
        assert key in s
    assert s["Ip"] > 0.01 and s["diverged"] is False
    assert not (tmp_path / "r.xz.png").exists()


def test_a_diverging_track_exits_1_and_says_so(tmp_path, capsys):
    assert pipeline.main(["track", "--U", "0.8", "-o", str(tmp_path / "d.parquet")]) == 1
    text = capsys.readouterr().out
    assert "DIVERGED" in text and "no Ip" in text
    assert read_log(tmp_path / "d.parquet").metadata["Ip"] is None


def test_track_refuses_two_controllers_and_bad_values(tmp_path, capsys):
    with pytest.raises(SystemExit):
        pipeline.main(["track", "--no-mfcs", "--T", "3", "-o", str(tmp_path / "x.parquet")])
    assert pipeline.main(["track", "--T", "2,x", "-o", str(tmp_path / "x.parquet")]) == 2
    assert "--T '2,x'" in capsys.readouterr().err
    assert pipeline.main(["track", "--gravity-residual", "0.5", "--plant", "urdf", "-o",
                          str(tmp_path / "x.parquet")]) == 2


def test_reproduce_and_montecarlo_refuse_to_overwrite(tmp_path, capsys):
    (tmp_path / "reproduce.md").write_text("old")
    assert pipeline.main(["reproduce", "-o", str(tmp_path)]) == 2
    (tmp_path / "montecarlo.md").write_text("old")
    assert pipeline.main(["montecarlo", "-o", str(tmp_path), "--n", "1"]) == 2
    assert capsys.readouterr().err.count("already exists") == 2
    assert (tmp_path / "reproduce.md").read_text() == "old"


def test_montecarlo_command(tmp_path, capsys):
    assert pipeline.main(["montecarlo", "--n", "2", "--controllers", "none,paper:3", "--plant", "eq19", "--jobs", "1",
                          "-o", str(tmp_path), "--json"]) == 0
    stats = json.loads(capsys.readouterr().out)
    assert set(stats) == {"none", "paper:3"} and stats["paper:3"]["runs"] == 2
    assert (tmp_path / "montecarlo.png").exists()
