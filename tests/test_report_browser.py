"""report.html as a reader sees it: Debian's chromium, headless, loads the page, every image and
the animation decode, nothing throws, and the screenshot is not blank. The arms are in the bag
as visualization_msgs/MarkerArray at about 30 per simulated second."""
import shutil
import subprocess

import matplotlib.image as mpimg
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from el_analysis.report import analyse
from el_experiment.run_dir import RunDir

CHROMIUM = shutil.which("chromium")


def _chromium(*args, timeout=120):
    return subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                           "--enable-logging=stderr", "--v=0", *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.system
def test_bag_holds_each_agents_arm_at_30_per_simulated_second(lockstep_run):
    with open(RunDir(lockstep_run).bag / "bag_0.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        arms = [(c.topic, m) for _, c, _, m in reader.iter_decoded_messages() if c.topic.endswith("/arm")]
    per_agent = {}
    for topic, msg in arms:
        per_agent.setdefault(topic, []).append(msg)
    assert sorted(per_agent) == [f"/el/agent_{i}/arm" for i in range(1, 6)]
    for topic, msgs in per_agent.items():
        assert 88 <= len(msgs) <= 94, (topic, len(msgs))          # 3 s at 30.3 per s, from t = 0
        own, ghost = msgs[-1].markers[1], msgs[-1].markers[0]
        assert own.ns == "arm" and len(own.points) == 3 and len(ghost.points) == 3
        assert own.header.frame_id == "world"


@pytest.mark.system
@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (scripts/el test installs it "
                    "as root)")
def test_report_html_renders_every_image_and_the_animation_in_chromium(lockstep_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(RunDir(lockstep_run).bag, RunDir(run).bag)
    analyse(run)
    page = run / "report" / "report.html"
    text = page.read_text()
    n_images = text.count("<img ")
    assert n_images >= 6 and text.count("data:image/gif;base64,") == 1
    dom = _chromium("--virtual-time-budget=5000", "--dump-dom", page.as_uri())
    assert dom.returncode == 0, dom.stderr[-2000:]
    assert f'data-images-rendered="{n_images}/{n_images}"' in dom.stdout, dom.stdout[-500:]
    assert "Uncaught" not in dom.stderr, dom.stderr[-2000:]
    shot = tmp_path / "report.png"
    res = _chromium("--window-size=1200,2400", f"--screenshot={shot}", page.as_uri())
    assert res.returncode == 0 and shot.exists(), res.stderr[-2000:]
    img = mpimg.imread(shot)
    assert img.shape[0] == 2400 and img.shape[1] == 1200
    # Not a blank page: the figures put many distinct colours on it.
    assert np.unique((img[..., :3] * 255).astype(np.uint8).reshape(-1, 3), axis=0).shape[0] > 50
