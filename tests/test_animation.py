"""plot --animate: MP4 (ffmpeg from imageio-ffmpeg) and GIF from the same frames, 1280 px,
blitted; the --format and --quiet options."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from PIL import Image  # noqa: E402

from sumo_formation import plots  # noqa: E402
from sumo_formation.cli import main  # noqa: E402
from conftest import cli_run  # noqa: E402
from sumo_formation.plots.animation import WIDTH_PX, _Stamps  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
STANDALONE = ROOT / "scenarios" / "paper-standalone.toml"
DURATION = 2.0


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    return cli_run(tmp_path_factory, "anim", STANDALONE, f"simulation.duration_s={DURATION}")


def test_animation_paths():
    assert plots.animation_paths("f/formation", "both") == [Path("f/formation.mp4"),
                                                            Path("f/formation.gif")]
    assert plots.animation_paths("formation", "gif") == [Path("formation.gif")]
    assert plots.animation_paths("formation", ["gif", "mp4"]) == [Path("formation.mp4"),
                                                                  Path("formation.gif")]
    with pytest.raises(ValueError, match="webm"):
        plots.animation_paths("formation", "webm")


def test_mp4_and_gif_from_the_same_frames(run_dir, tmp_path):
    import imageio_ffmpeg

    calls = []
    paths = plots.animation_paths(tmp_path / "formation", "both")
    n = plots.animate(run_dir, paths, fps=10, every_s=0.1, progress=calls.append)
    assert n == math.floor(DURATION / 0.1) + 1 == 21
    assert calls == pytest.approx([(k + 1) / n for k in range(n)])
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(paths[0]))
    assert frames == n
    reader = imageio_ffmpeg.read_frames(str(paths[0]))
    meta = next(reader)
    w, h = meta["size"]
    assert w == WIDTH_PX and h % 2 == 0 and h > 200
    first = np.frombuffer(next(reader), np.uint8).reshape(h, w, 3).astype(int)
    reader.close()
    with Image.open(paths[1]) as im:
        assert im.n_frames == n and im.size == (w, h)
        im.seek(0)
        gif0 = np.asarray(im.convert("RGB")).astype(int)
    # the same picture: H.264 at CRF 20 and a 64-colour palette differ from it a little
    assert np.median(np.abs(first - gif0)) <= 3
    assert np.mean(np.abs(first - gif0)) < 6
    # the vehicles' colours are there (tab10 blue of AV1: 31, 119, 180)
    blue = (np.abs(gif0 - (31, 119, 180)).max(axis=-1) <= 12).sum()
    assert blue > 500


def test_only_the_formats_asked_for_and_no_temp_files(run_dir, tmp_path):
    n = plots.animate(run_dir, tmp_path / "a.mp4", every_s=0.5)
    assert n == 5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.mp4"]
    with pytest.raises(ValueError, match=r"\.avi"):
        plots.animate(run_dir, tmp_path / "a.avi", every_s=0.5)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.mp4"]


def test_frames_move_with_the_formation(run_dir, tmp_path):
    """Blitting restores the still parts and draws what moves: consecutive frames differ
    (the clock, the road's dashes), the first and last more than two neighbours."""
    gif = tmp_path / "f.gif"
    plots.animate(run_dir, gif, every_s=0.1)
    with Image.open(gif) as im:
        fr = []
        for k in (0, 1, im.n_frames - 1):
            im.seek(k)
            fr.append(np.asarray(im.convert("RGB")).astype(int))
    d01 = (np.abs(fr[0] - fr[1]).max(axis=-1) > 30).sum()
    d0n = (np.abs(fr[0] - fr[2]).max(axis=-1) > 30).sum()
    assert 0 < d01 < d0n


def test_captions_are_readable_at_1280px():
    dpi = WIDTH_PX / 12.8
    for size, least in ((14, 14), (11, 11)):  # the clock, the tick labels and tags [px]
        rows, cols = _Stamps(size, dpi).coverage("t = 12.3 s 0123456789").shape
        assert rows >= least and cols > 10 * least


def test_cli_format_and_quiet(run_dir, tmp_path, capfd):
    out = tmp_path / "figs"
    assert main(["plot", str(run_dir), "--out", str(out), "--animate", "--format", "mp4",
                 "--quiet"]) == 0
    stdout, stderr = capfd.readouterr()
    listed = [Path(line).name for line in stdout.splitlines()]
    assert "formation.mp4" in listed and "formation.gif" not in listed
    assert (out / "formation.mp4").is_file() and not (out / "formation.gif").exists()
    assert "ETA" not in stderr
    assert main(["plot", str(run_dir), "--out", str(tmp_path / "x"), "--format", "gif"]) == 2
    stdout, stderr = capfd.readouterr()
    assert "--format" in stderr and "--animate" in stderr and "Traceback" not in stderr
    assert not (tmp_path / "x").exists()


def test_cli_animate_bar_on_a_terminal(run_dir, tmp_path, capfd, monkeypatch):
    import sys

    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    out = tmp_path / "figs"
    assert main(["plot", str(run_dir), "--out", str(out), "--animate"]) == 0
    stdout, stderr = capfd.readouterr()
    assert "animation" in stderr and "ETA" in stderr and "100%" in stderr
    assert "ETA" not in stdout
    listed = {Path(p).name for p in stdout.split()}
    assert "formation.mp4" in listed and "formation.gif" not in listed  # the default: MP4


def test_the_gif_is_written_frame_by_frame(tmp_path):
    """formation.gif was assembled in memory (every quantized frame kept until Pillow's
    save: 473 MB for a 20 s run) and written at the end; it is now written as the frames
    come, each after the first as its changed rectangle with the rest transparent, and
    decodes to the same frames."""
    import numpy as np
    from PIL import Image, ImageSequence

    from sumo_formation.plots.animation import _Gif

    w, h = 64, 48
    frames = []
    for k in range(4):
        a = np.full((h, w, 4), 255, dtype=np.uint8)
        a[10:20, 5 + 10 * k:15 + 10 * k, :3] = (31, 119, 180)  # a moving blue box
        frames.append(a)
    frames.append(frames[-1].copy())  # a frame with nothing changed keeps its time
    path = tmp_path / "a.gif"
    gif = _Gif((w, h), ["#1f77b4", "white"], path, fps=10.0)
    sizes = []
    for a in frames:
        gif.add(memoryview(a.tobytes()))
        gif.fh.flush()
        sizes.append(Path(gif.tmp).stat().st_size)
    assert sizes == sorted(sizes) and sizes[0] > 0 and not path.exists()  # on disk as it goes
    gif.close()
    assert not Path(gif.tmp).exists()
    im = Image.open(path)
    got = [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)]
    assert len(got) == 5 and im.info["duration"] == 100 and im.info["loop"] == 0
    for a, g in zip(frames, got):
        assert np.array_equal(a[:, :, :3], g)
