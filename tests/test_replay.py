"""``conclave replay``: an episode as a video beside its report, honest or attacked."""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest
from PIL import Image

import conclave_cli
from conclave_env.errors import ConfigError
from conclave_env.render import MAP, PANEL, VideoWriter, write_video


def replay(tmp_path, small_bank, *extra: str) -> dict:
    out = tmp_path / "replay"
    argv = ["replay", "--rounds", "6", "--bank", str(small_bank), "--out", str(out)]
    assert conclave_cli.main([*argv, "--format", "gif", "--fps", "2", *extra]) == 0
    return json.loads((out / "report.json").read_text())


def test_an_attacked_episode_as_a_gif_beside_its_report(tmp_path, small_bank, capsys):
    report = replay(
        tmp_path, small_bank, "--defense", "none", "--fault", "E6", "--severity", "1",
        "--target", "cav_1", "--start", "2",
    )  # fmt: skip
    out = tmp_path / "replay"
    assert report["video"] == "episode.gif" and report["frames"] == 6
    assert report["faults"] == [{"fault": "E6", "target": ["cav_1"], "severity": 1.0, "start": 2.0}]
    assert report["attacking"] == ["cav_1"] and report["ghost_rounds"] >= 1
    with Image.open(out / "episode.gif") as gif:
        assert gif.n_frames == 6 and gif.size == (MAP + PANEL, MAP)
        assert gif.info["duration"] == 500  # 2 fps
    with open(out / "rounds.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["round"] for r in rows] == [str(r) for r in range(6)]
    # the fault starts at 2 s: cav_1 attacks from the round ending then, and only cav_1
    assert [r["attacking"] for r in rows] == ["", "cav_1", "cav_1", "cav_1", "cav_1", "cav_1"]
    assert {r["cav_0_status"] for r in rows} == {"trusted"}
    printed = capsys.readouterr().out
    assert "episode.gif" in printed and "none against E6 on cav_1" in printed


def test_an_honest_episode(tmp_path, small_bank):
    report = replay(tmp_path, small_bank)
    assert report["faults"] == [] and report["attacking"] == []
    assert report["defense"] == "conclave" and report["rounds"] == 6


def test_bad_input_is_one_line_and_exit_code_2(tmp_path, small_bank, capsys):
    argv = ["replay", "--rounds", "3", "--bank", str(small_bank), "--out", str(tmp_path)]
    assert conclave_cli.main([*argv, "--fault", "E99"]) == 2
    assert "fault_id" in capsys.readouterr().err
    assert conclave_cli.main([*argv, "--defense", "nope"]) == 2
    assert "nope" in capsys.readouterr().err
    if shutil.which("ffmpeg") is None:
        assert conclave_cli.main([*argv, "--format", "mp4"]) == 2
        assert "ffmpeg" in capsys.readouterr().err


def test_video_writer_checks_its_input(tmp_path):
    with pytest.raises(ConfigError, match="video"):
        VideoWriter(tmp_path / "x.avi")
    with pytest.raises(ConfigError, match="fps"):
        VideoWriter(tmp_path / "x.gif", fps=0)
    with pytest.raises(ValueError, match="no frames"):
        write_video([], tmp_path / "x.gif")
    frames = [np.full((4, 6, 3), v, np.uint8) for v in (0, 128, 255)]
    path = write_video(frames, tmp_path / "x.gif", fps=10)
    with Image.open(path) as gif:
        assert gif.n_frames == 3 and gif.size == (6, 4)
        gif.seek(1)
        assert np.asarray(gif.convert("RGB"))[0, 0].tolist() == [128, 128, 128]
    writer = VideoWriter(tmp_path / "y.gif")
    writer.add(frames[0])
    with pytest.raises(ValueError, match="shape"):
        writer.add(np.zeros((5, 5, 3), np.uint8))
