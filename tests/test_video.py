"""eval.video: GIFs of greedy evaluation episodes, from real trainings; recording changes nothing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from conftest import SMOKE
from dqnrepro.video import as_frame, gif_frames, write_gif


def _gif_size(path: Path) -> tuple[int, int]:
    with Image.open(path) as gif:
        return gif.size


def test_recording_changes_nothing_and_each_video_holds_its_episode(train, client):
    base = [*SMOKE, "+experiment=cartpole_corrected", "num_seeds=2", "eval.episodes=3"]
    plain = train(base, study="video-off")
    recorded = train([*base, "eval.video=true", "eval.video_episodes=3"], study="video-on")
    for a, b in zip(plain.agents, recorded.agents, strict=True):
        np.testing.assert_array_equal(a.episode_returns, b.episode_returns)
        assert a.final_eval_mean == b.final_eval_mean
        weights_a = torch.load(Path(a.checkpoint).parent / "policy.pt", weights_only=True)["online"]
        weights_b = torch.load(Path(b.checkpoint).parent / "policy.pt", weights_only=True)["online"]
        assert all(torch.equal(weights_a[k], weights_b[k]) for k in weights_a)
        folder = Path(b.checkpoint).parent
        videos = [folder / "eval_video.gif", folder / "eval_video_1.gif", folder / "eval_video_2.gif"]
        assert all(v.is_file() and not v.is_symlink() for v in videos)
        # CartPole's return is its episode's length: one frame per step plus the reset's
        frames = [gif_frames(v, fps=50) for v in videos]  # CartPole renders at 50 fps
        assert sum(frames) - 3 == pytest.approx(3 * b.final_eval_mean)
        assert {_gif_size(v) for v in videos} == {(300, 200)}  # 600x400 reduced to fit 320 pixels
        logged = {f.path for f in client.list_artifacts(b.run_id)}
        assert {v.name for v in videos} <= logged
        # recording is not part of what the agents learn: both jobs are the same variant
        assert client.get_run(b.run_id).data.tags["variant"] == client.get_run(a.run_id).data.tags["variant"]
    assert not list(Path(plain.agents[0].checkpoint).parent.glob("*.gif"))


def test_a_long_episode_is_capped(train):
    # an untrained MountainCar agent never reaches the flag: every evaluation episode lasts 200 steps
    result = train(
        [*SMOKE, "env=mountaincar", "eval.episodes=2", "eval.video=true", "eval.video_max_frames=50"]
    )
    folder = Path(result.agents[0].checkpoint).parent
    assert result.agents[0].final_eval_mean == -200.0
    assert gif_frames(folder / "eval_video.gif", fps=30) == 50
    assert not (folder / "eval_video_1.gif").exists()  # video_episodes defaults to 1


def test_minatar_frames_are_enlarged(train):
    pytest.importorskip("minatar")
    result = train([*SMOKE, "+experiment=minatar_dqn", "eval.video=true", "eval.video_max_frames=30"])
    video = Path(result.agents[0].checkpoint).parent / "eval_video.gif"
    assert 2 <= gif_frames(video, fps=10) <= 30
    assert _gif_size(video) == (160, 160)  # the 10x10 grid, each cell 16x16 pixels


def test_gif_writer_on_hand_made_frames(tmp_path):
    frames = [np.full((4, 6, 3), v, dtype=np.uint8) for v in (0, 0, 0, 255, 255)]  # repeats get merged
    path = write_gif(frames, tmp_path / "v.gif", fps=50, max_width=320)
    assert gif_frames(path, fps=50) == 5 and _gif_size(path) == (162, 108)  # 6 pixels x 27 >= 160
    with Image.open(path) as gif:
        assert gif.n_frames == 2 and gif.info["duration"] == 60 and gif.info["loop"] == 0  # 3 x 20 ms
    assert not list(tmp_path.glob("*.tmp"))
    floats = as_frame(np.ones((2, 2, 3)))  # MinAtar renders floats in [0, 1]
    assert floats.dtype == np.uint8 and (floats == 255).all()
    with pytest.raises(ValueError, match="shape"):
        as_frame(np.zeros((4, 4)))


def test_frames_are_kept_at_the_gifs_size_and_counted_in_the_memory_estimate():
    """A 600x400 render is kept at 300x200 while its episode is recorded (a quarter of the bytes), the
    same pixels the GIF writer would have made of it; the estimate counts what one agent's videos hold."""
    from types import SimpleNamespace

    from dqnrepro.memory import VIDEO_COPIES, video_bytes

    render = np.random.default_rng(0).integers(0, 256, (400, 600, 3), dtype=np.uint8)
    kept = as_frame(render, max_width=320)
    assert kept.shape == (200, 300, 3) and kept.nbytes == render.nbytes // 4
    np.testing.assert_array_equal(kept, np.asarray(Image.fromarray(render).reduce(2)))
    assert as_frame(render, max_width=600).shape == render.shape  # fits: as rendered
    e = SimpleNamespace(video=True, video_episodes=3, episodes=2, video_max_frames=1_000)
    # 2 episodes recorded (no more than are played) x 1,000 frames x 180,000 bytes x the copies
    assert video_bytes(kept.nbytes, SimpleNamespace(eval=e)) == int(2 * 1_000 * 180_000 * VIDEO_COPIES)
    assert video_bytes(kept.nbytes, SimpleNamespace(eval=SimpleNamespace(**{**vars(e), "video": False}))) == 0


def test_the_report_shows_each_variants_median_seed(train, store_uri, tmp_path):
    from analysis.report import main

    study = "video-report"
    result = train([*SMOKE, "+experiment=cartpole_corrected", "num_seeds=3", "eval.video=true"], study=study)
    train(
        [*SMOKE, "+experiment=cartpole_corrected", "num_seeds=2", "optimizer.lr=0.01"], study=study
    )  # no videos
    assert main(["--store", store_uri, "--study", study, "--out", str(tmp_path / "r")]) == 0
    folder = tmp_path / "r" / study
    median = sorted(result.agents, key=lambda a: (a.final_eval_mean, a.seed))[1]
    page = (folder / "report.md").read_text()
    assert "## The learned policies" in page and f"seed {median.seed}, final eval" in page
    (video,) = folder.glob("video_*.gif")
    assert video.read_bytes() == (Path(median.checkpoint).parent / "eval_video.gif").read_bytes()


def test_video_keys_may_change_on_resume_and_stay_out_of_the_variant():
    from dqnrepro.job import variant_of
    from dqnrepro.resume import RESUME_MAY_DIFFER, config_differences

    saved = {"eval": {"episodes": 10, "video": False, "video_episodes": 1}, "agent": {"gamma": 0.99}}
    now = {"eval": {"episodes": 10, "video": True, "video_episodes": 2}, "agent": {"gamma": 0.99}}
    assert config_differences(saved, now, RESUME_MAY_DIFFER) == []
    now["eval"]["episodes"] = 5  # what is evaluated still must match
    assert config_differences(saved, now, RESUME_MAY_DIFFER) == ["eval.episodes: checkpoint 10, now 5"]
    assert (
        variant_of(["+experiment=cartpole_corrected", "eval.video=true", "eval.video_episodes=2"])
        == "+experiment=cartpole_corrected"
    )
    assert (
        variant_of(["+experiment=cartpole_corrected", "eval.episodes=5"])
        == "+experiment=cartpole_corrected eval.episodes=5"
    )
