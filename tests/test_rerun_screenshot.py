"""A replay's ``.rrd``, served with the web viewer on 127.0.0.1 (``rotorscope view`` does the
same), renders the torque dashboard in headless Chromium (software WebGL): the speed and torque
plots are drawn in their colours, not a blank or an error page.

Without ``/usr/bin/chromium`` it is skipped, except where ``ROTORSCOPE_REQUIRE_BROWSER=1`` says the
browser must be there (``.ci/run`` installs it and sets that). ``ROTORSCOPE_SCREENSHOT=FILE`` also
keeps the screenshot: ``ROTORSCOPE_SCREENSHOT=docs/img/rerun_torque.png .venv/bin/python -m pytest
tests/test_rerun_screenshot.py`` makes the README's image.
"""

import importlib.util
import io
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

import pipeline.chains as chains
from pipeline.cli import main
from pipeline.rerun_viewer import ViewerServer
from pipeline.testing import stand_in_chains, write_recording
from rerun_helpers import TORQUE_ONLY_RIG, HeadlessChromium, bench_channels, fake_stages, free_port

CHROMIUM = "/usr/bin/chromium"
DEMO = Path(__file__).parent.parent / "recordings" / "torque_demo.mcap"
SPEED_BLUE, TORQUE_RED = (31, 119, 180), (214, 39, 40)
#: a drawn dashboard has many colours (plots, labels, anti-aliasing); a blank or error page few
MIN_COLOURS = 200
#: how long the viewer may take to load and draw (software WebGL: 15-25 s here)
DRAW_TIMEOUT_S = 120

needs_browser = pytest.mark.skipif(not os.path.exists(CHROMIUM) and os.environ.get("ROTORSCOPE_REQUIRE_BROWSER") != "1",
                                   reason="no /usr/bin/chromium")


def pixels_near(png: bytes, rgb, tol_deg: float = 8.0, min_saturation: int = 60) -> int:
    """Pixels of ``rgb``'s hue (within ``tol_deg``), saturated: a line under the translucent grey
    truth keeps its hue but not its exact colour, so the hue is what says it is drawn."""
    from PIL import Image
    hsv = np.asarray(Image.open(io.BytesIO(png)).convert("RGB").convert("HSV")).astype(int)
    hue = int(np.asarray(Image.new("RGB", (1, 1), tuple(rgb)).convert("HSV"))[0, 0, 0])
    d = np.abs(hsv[..., 0] - hue)
    d = np.minimum(d, 256 - d)
    return int(((d <= tol_deg * 256 / 360) & (hsv[..., 1] >= min_saturation) & (hsv[..., 2] >= 60)).sum())


def colours(png: bytes) -> int:
    from PIL import Image
    a = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    return len(np.unique(a.reshape(-1, 3), axis=0))


@needs_browser
def test_web_viewer_renders_the_torque_dashboard_of_a_replays_rrd(tmp_path, monkeypatch):
    assert os.path.exists(CHROMIUM), "ROTORSCOPE_REQUIRE_BROWSER=1 but no /usr/bin/chromium"
    real_chain = DEMO.exists() and importlib.util.find_spec("stages.torque.chain") is not None
    if real_chain:
        recording = DEMO
    else:
        monkeypatch.setattr(chains, "registered", stand_in_chains(fake_stages))
        recording = tmp_path / "bench.mcap"
        ch = bench_channels(0.5)
        del ch["/ecs1/code"]
        write_recording(recording, ch, rig_text=TORQUE_ONLY_RIG)
    rrd = tmp_path / "torque.rrd"
    assert main(["replay", str(recording), "--out", str(tmp_path / "r.mcap"), "--rerun", str(rrd),
                 "--quiet"]) == 0
    server = ViewerServer("127.0.0.1", free_port(), free_port(), files=(rrd,))
    browser = None
    try:
        assert server.web_url.startswith("http://127.0.0.1:")
        browser = HeadlessChromium(CHROMIUM)
        browser.open(server.web_url)
        deadline, png, last = time.monotonic() + DRAW_TIMEOUT_S, b"", None
        while time.monotonic() < deadline:      # until drawn and still (the viewer ingests slowly)
            time.sleep(4)
            png = browser.screenshot()
            if png == last and pixels_near(png, SPEED_BLUE) > 200:
                break
            last = png
        (tmp_path / "shot.png").write_bytes(png)
        assert pixels_near(png, SPEED_BLUE) > 200, f"no speed plot drawn; see {tmp_path / 'shot.png'}"
        assert colours(png) > MIN_COLOURS, f"a blank or error page; see {tmp_path / 'shot.png'}"
        if real_chain:
            assert pixels_near(png, TORQUE_RED) > 200, f"no torque plot drawn; see {tmp_path / 'shot.png'}"
        keep = os.environ.get("ROTORSCOPE_SCREENSHOT")
        if keep:
            shutil.copy(tmp_path / "shot.png", keep)
    finally:
        if browser is not None:
            browser.close()
        server.stop()
