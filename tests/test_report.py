"""bwuq.reporting: the HTML report is one self-contained file, the Markdown references real PNGs."""

import base64
import io
import re
import shutil
from html.parser import HTMLParser

import pytest

from bwuq.cli import main
from bwuq.errors import RecordError
from bwuq.reporting import FIGURES, make_report

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def sampled(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    iso, out = root / "iso", root / "out"
    assert main(["simulate", "--out", str(iso), "--preset", "set1", "--amplitudes", "2,4,6", "--periods", "8",
                 "--eps", "0.05", "--seed", "3"]) == 0
    assert main(["sample", str(iso), "--out", str(out), "--harmonics", "5", "--steps", "600", "--quiet"]) == 0
    return iso, out


@pytest.fixture(scope="module")
def report(sampled):
    iso, out = sampled
    html_path, md_path = make_report(iso, out, max_draws=60, seed=5)
    return out, html_path, md_path


class _Collect(HTMLParser):
    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.tags, self.imgs, self.attrs, self.text = [], [], [], []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        for k, v in attrs:
            if tag == "img" and k == "src":
                self.imgs.append(v)
            else:
                self.attrs.append((tag, k, v or ""))

    handle_startendtag = handle_starttag

    def handle_data(self, data):
        self.text.append(data)


def test_writes_both_files(report):
    out, html_path, md_path = report
    assert html_path == out / "report.html" and md_path == out / "report.md"
    assert html_path.stat().st_size > 0 and md_path.stat().st_size > 0
    assert not list(out.glob(".*.tmp")) and not list((out / "figures").glob(".*.tmp"))


def test_html_is_self_contained(report):
    _, html_path, _ = report
    text = html_path.read_text(encoding="utf-8")
    p = _Collect()
    p.feed(text)
    p.close()
    assert len(FIGURES) >= 5
    assert len(p.imgs) == len(FIGURES)
    matplotlib_image = pytest.importorskip("matplotlib.image")
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover
        Image = None
    for src in p.imgs:
        head = "data:image/png;base64,"
        assert src.startswith(head)
        data = base64.b64decode(src[len(head):], validate=True)
        assert data.startswith(PNG)
        assert matplotlib_image.imread(io.BytesIO(data), format="png").ndim == 3
        if Image is not None:
            with Image.open(io.BytesIO(data)) as im:
                im.verify()
    # nothing that could fetch anything: no scripts, stylesheets, frames, embedded objects
    for tag in ("script", "link", "iframe", "object", "embed", "source", "base", "frame", "audio", "video"):
        assert tag not in p.tags, tag
    assert p.tags.count("img") == len(FIGURES)
    for tag, key, value in p.attrs:
        assert "//" not in value and "http" not in value.lower(), (tag, key, value)
        assert key not in ("href", "srcset", "action", "background", "poster"), (tag, key)
    body = "".join(p.text)  # includes the inline CSS
    for bad in ("http://", "https://", "//", "url(", "@import"):
        assert bad not in body, bad
    # the raw file outside the data URIs too
    stripped = re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]+", "", text)
    assert "//" not in stripped and "<script" not in stripped.lower()


def test_html_content(report, sampled):
    _, html_path, _ = report
    text = html_path.read_text(encoding="utf-8")
    for part in ("synthetic", "t01.csv", "R-hat", "ESS bulk", "z_m", "bwuq sample", "--seed 0", "seed 5"):
        assert part in text, part


def test_markdown_references_figures(report):
    out, _, md_path = report
    md = md_path.read_text(encoding="utf-8")
    for name, _ in FIGURES:
        assert f"](figures/{name})" in md, name
        f = out / "figures" / name
        assert f.is_file() and f.read_bytes().startswith(PNG)
    assert "data:image" not in md


def test_missing_posterior_raises(sampled, tmp_path):
    iso, out = sampled
    for name in ("summary.json", "identify.json"):
        shutil.copy(out / name, tmp_path / name)
    with pytest.raises(RecordError, match="posterior.nc"):
        make_report(iso, tmp_path)
    with pytest.raises(RecordError, match="missing"):
        make_report(iso, tmp_path / "nowhere")
