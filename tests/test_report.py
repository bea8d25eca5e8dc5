"""bwuq.reports.reporting: the HTML report is one self-contained file, the Markdown references real PNGs."""

import base64
import io
import re
import shutil
from html.parser import HTMLParser

import pytest

from bwuq.cli import main
from bwuq.errors import RecordError
from bwuq.reports.reporting import FIGURES, make_report

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def sampled(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    iso, out = root / "iso", root / "out"
    assert main(["simulate", "--out", str(iso), "--preset", "set1", "--amplitudes", "2,4,6", "--periods", "8",
                 "--eps", "0.05", "--seed", "3"]) == 0
    assert main(["sample", str(iso), "--out", str(out), "--harmonics", "5", "--steps", "300", "--quiet"]) == 0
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
    assert len(p.imgs) == len(FIGURES) + 3  # and bwuq inspect's figure of each of the 3 records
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
    assert p.tags.count("img") == len(FIGURES) + 3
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


# --------------------------------------------------------------------------- layout, units, staleness

class _Sections(HTMLParser):
    """The order of h2 headings and table ids, and the text inside <details>."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.order, self.depth, self.details = [], 0, []
        self._h2 = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "h2":
            self._h2 = True
        elif tag == "table":
            self.order.append(("table", a.get("id")))
        elif tag == "details":
            self.depth += 1

    def handle_endtag(self, tag):
        if tag == "h2":
            self._h2 = False
        elif tag == "details":
            self.depth -= 1

    def handle_data(self, data):
        if self._h2:
            self.order.append(("h2", data))
        if self.depth:
            self.details.append(data)


def test_answer_comes_first(report):
    _, html_path, _ = report
    p = _Sections()
    p.feed(html_path.read_text(encoding="utf-8"))
    assert p.order[0] == ("table", "parameters")  # before any heading
    heads = [v for k, v in p.order if k == "h2"]
    assert heads.index("Engineering quantities") < heads.index("Model adequacy") < heads.index("Figures") \
        < heads.index("Data")
    ids = [v for k, v in p.order if k == "table"]
    assert ids.index("parameters") < ids.index("engineering") < ids.index("adequacy")
    details = "".join(p.details)
    assert '"samples_per_period"' in details  # the settings JSON is collapsed
    assert "Verdict:" in html_path.read_text(encoding="utf-8")


def _with_units(iso, tmp_path):
    new = tmp_path / "iso"
    shutil.copytree(iso, new)
    m = new / "isolator.toml"
    m.write_text(m.read_text() + '\n[units]\ndisplacement = "mm"\nforce = "kN"\ntime = "s"\n')
    return new


def test_units_in_tables_and_axes(sampled, tmp_path, monkeypatch):
    import bwuq.reports.figures as fg
    iso, out = sampled
    iso_u, out_u = _with_units(iso, tmp_path), tmp_path / "out"
    shutil.copytree(out, out_u)
    for name in ("report.html", "report.md", "report.json"):
        (out_u / name).unlink(missing_ok=True)
    labels = []
    real = fg.png_bytes

    def spy(fig, dpi=110):
        labels.extend(t for ax in fig.axes if ax.get_visible() for t in (ax.get_xlabel(), ax.get_ylabel()) if t)
        return real(fig, dpi=40)

    monkeypatch.setattr(fg, "png_bytes", spy)
    html_path, md_path = make_report(iso_u, out_u, max_draws=20, seed=1)
    text = html_path.read_text(encoding="utf-8")
    for part in ("kN/mm", "kN·mm", "kN^(1-n)/mm", "displacement in mm", "amplitude (mm)", "noise (harmonics) (kN)"):
        assert part in text, part
    assert "units not given" not in text
    joined = " | ".join(labels)
    for part in ("displacement (mm)", "restoring force r (kN)", "time (s)", "effective stiffness K_eff (kN/mm)",
                 "displacement amplitude (mm)"):
        assert part in joined, part
    assert "units not given" not in joined


def test_no_units_says_so(report):
    _, html_path, _ = report
    assert "units not given" in html_path.read_text(encoding="utf-8")


def test_resume_refreshes_the_report(sampled, tmp_path):
    import json
    iso, out = sampled
    copy = tmp_path / "out"
    shutil.copytree(out, copy)
    assert main(["report", str(iso), "--out", str(copy), "--draws", "20", "--seed", "2"]) == 0
    before = json.loads((copy / "report.json").read_text())
    assert main(["sample", str(iso), "--out", str(copy), "--harmonics", "5", "--steps", "320", "--resume",
                 "--quiet"]) == 0
    after = json.loads((copy / "report.json").read_text())
    assert (before["steps"], after["steps"]) == (300, 320)
    assert after["draws"] == 20 and after["seed"] == 2  # refreshed as it was made
    assert "320 steps" in (copy / "report.html").read_text(encoding="utf-8")


def test_unrefreshable_report_is_marked_stale(sampled, tmp_path):
    from bwuq.errors import RecordWarning
    from bwuq.reports.reporting import STALE, refresh_report
    iso, out = sampled
    copy = tmp_path / "out"
    shutil.copytree(out, copy)
    (copy / "report.html").write_text("<html><body><p>old</p></body></html>")
    (copy / "report.md").write_text("old\n")
    (copy / "report.json").write_text('{"manifest": "%s", "draws": 10, "seed": 0}' % (tmp_path / "gone.toml"))
    with pytest.warns(RecordWarning, match="stale"):
        assert refresh_report(copy) is None
    assert STALE in (copy / "report.html").read_text() and STALE in (copy / "report.md").read_text()
