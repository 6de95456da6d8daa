"""Videos of a trained policy: written, decodable, the expected number of frames; bad targets
refused in one line with nothing written."""

import builtins

import pytest

from ermrl.cli import main
from ermrl.training import loop
from helpers import snapshot, tiny

pytest.importorskip("imageio", reason="the video extra is not installed")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return loop.run(tiny(tmp_path_factory.mktemp("v") / "run", algo="td3",
                         env="InvertedPendulum-v5", total_steps=300, warmup_steps=300))


def renderer_or_skip():
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import gymnasium as gym

        env = gym.make("InvertedPendulum-v5", render_mode="rgb_array", width=64, height=64)
        env.reset(seed=0)
        env.render()
        env.close()
    except Exception as e:
        pytest.skip(f"no MuJoCo renderer here: {type(e).__name__}: {e}")


@pytest.mark.parametrize("ext", ["mp4", "gif"])
def test_video_has_the_frames_asked_for(run_dir, tmp_path, capsys, ext):
    import imageio.v3 as iio

    renderer_or_skip()
    out = tmp_path / f"clip.{ext}"
    # InvertedPendulum renders at 25 fps: 0.8 s is 20 frames, over as many of the untrained
    # policy's short episodes as it takes.
    assert main(["evaluate", str(run_dir), "--video", str(out), "--seconds", "0.8",
                 "--episodes", "20", "--size", "96"]) == 0
    assert f"{out}: 20 frames at 25 fps" in capsys.readouterr().out
    frames = (iio.imread(out, index=None) if ext == "gif"
              else list(iio.imiter(out, plugin="FFMPEG")))
    assert len(frames) == 20 and frames[0].shape == (96, 96, 3)
    assert [p.name for p in tmp_path.iterdir()] == [out.name]  # no temporary file left


@pytest.mark.parametrize("target, message", [
    ("clip.avi", "give a file ending in .mp4 or .gif"),
    ("nowhere/clip.mp4", "folder"),
])
def test_bad_video_targets_are_one_line(run_dir, tmp_path, capsys, target, message):
    before = snapshot(tmp_path)
    assert main(["evaluate", str(run_dir), "--video", str(tmp_path / target)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ermrl evaluate: error: --video") and message in err
    assert len(err.strip().splitlines()) == 1 and snapshot(tmp_path) == before


def test_a_missing_video_extra_is_one_line(run_dir, tmp_path, capsys, monkeypatch):
    real = builtins.__import__

    def no_imageio(name, *a, **k):
        if name.startswith("imageio"):
            raise ImportError(name)
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_imageio)
    assert main(["evaluate", str(run_dir), "--video", str(tmp_path / "c.mp4")]) == 2
    assert "videos need the video extra: pip install 'ermrl[video]'" in capsys.readouterr().err


def test_report_films_the_best_seed_of_each_row(run_dir, tmp_path):
    import shutil

    renderer_or_skip()
    runs = tmp_path / "runs"
    shutil.copytree(run_dir, runs / run_dir.name)
    rep = tmp_path / "report"
    assert main(["report", str(runs), "--out", str(rep), "--reps", "100", "--videos",
                 "--video-seconds", "0.4"]) == 0
    clip = rep / "video_td3_invertedpendulum-v5.mp4"
    assert clip.is_file() and clip.stat().st_size > 0
    page = (rep / "report.html").read_text()
    assert '<video controls loop muted src="data:video/mp4;base64,' in page
    assert "TD3 on InvertedPendulum-v5: td3-base-InvertedPendulum-v5-s0 (final return" in page
