"""``taskrl report --html``: what the page says (parsed, no browser; tests/report/
test_browser.py opens it in Chromium), that it is self-contained, that it leaves the run dirs
alone, and that the thesis numbers it shows are the theses' own."""

from __future__ import annotations

import re
from html.parser import HTMLParser
from pathlib import Path

import pytest
from fake_sweeps import FakeSweep, build_fake_sweep

from taskrl.cli import main
from taskrl.errors import TaskRLError
from taskrl.report.html import thesis_numbers, write_html_reports

PAPERS = Path(__file__).resolve().parents[2].parent / "shared" / "papers"


class _Tables(HTMLParser):
    """Every <table class=...>: its class, data-family and rows of cell texts."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: list[dict] = []
        self._cell: list[str] | None = None
        self._row: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list) -> None:
        a = dict(attrs)
        if tag == "table":
            self.tables.append({"class": a.get("class"), "family": a.get("data-family"),
                                "rows": []})
        elif tag == "tr" and self.tables:
            self._row = []
        elif tag in ("td", "th") and self._row is not None:
            self._cell = []

    def handle_endtag(self, tag: str) -> None:
        if tag in ("td", "th") and self._cell is not None and self._row is not None:
            self._row.append(" ".join("".join(self._cell).split()))
            self._cell = None
        elif tag == "tr" and self._row is not None:
            self.tables[-1]["rows"].append(self._row)
            self._row = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell.append(data)


def tables(page: Path, cls: str, family: str | None = None) -> list[list[list[str]]]:
    p = _Tables()
    p.feed(page.read_text())
    return [t["rows"] for t in p.tables
            if t["class"] == cls and (family is None or t["family"] == family)]


def row(rows: list[list[str]], first: str, col: int = 0) -> dict[str, str]:
    """The row whose column ``col`` is ``first``, as {header: cell}."""
    header = rows[0]
    hits = [r for r in rows[1:] if r[col] == first]
    assert len(hits) == 1, (first, [r[col] for r in rows[1:]])
    return dict(zip(header, hits[0], strict=True))


def test_one_page_per_sweep_via_the_cli(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    sweep = build_fake_sweep(tmp_path / "a")
    other = build_fake_sweep(tmp_path / "b")  # same sweep name: pages get the parent's name
    out = tmp_path / "out"
    assert main(["report", str(sweep.root), str(other.root), "--html", "--out", str(out),
                 "--with", str(sweep.extra)]) == 0
    pages = sorted(p.name for p in out.iterdir())
    assert pages == ["a_fake-sweep.html", "b_fake-sweep.html"]
    assert capsys.readouterr().out.count("page: ") == 2


def test_final_table_mean_and_iqm(fake_sweep: FakeSweep) -> None:
    """Seeds' last returns OFFSET + (0, 1, 2, 3, 16): mean OFFSET + 4.4, IQM OFFSET + 2."""
    (final,) = tables(fake_sweep.html, "final", "PointReacher")
    air = row(final, "gh-pointreacher-air")
    assert air["seeds"] == "5" and air["env steps"] == "1000"
    assert air["final eval return: mean [95% CI]"].startswith("8.400 [")
    assert air["IQM [95% CI]"].startswith("6.000 [")
    (gather,) = tables(fake_sweep.html, "final", "SnakeGather")
    assert row(gather, "ppo-snakegather-quick")["IQM [95% CI]"] == "n=2 < 5"  # < 5 seeds


def test_fig_3_4_strategies_in_thesis_order(fake_sweep: FakeSweep) -> None:
    (t,) = tables(fake_sweep.html, "thesis-fig34", "PointReacher")
    assert [r[1] for r in t[1:]] == ["none", "random", "her", "advantage", "air"]
    assert [r[-1] for r in t[1:]] == ["5", "4", "3", "2", "1"]  # rank by mean
    assert row(t, "AIR (approximate IRL)")["seeds"] == "5"
    page = fake_sweep.html.read_text()
    assert "thesis 001, Figure 3.4 (p. 27)" in page and "10 seed(s)" in page


def test_table_2_1_ours_beside_the_thesis(fake_sweep: FakeSweep) -> None:
    (t,) = tables(fake_sweep.html, "thesis-table21", "SnakeGather")
    assert [r[0] for r in t[1:]] == ["Flat PPO", "HiPPO, p = 10", "HiPPO random p"]
    ppo = row(t, "Flat PPO")  # transfer.json: initial 3, mass 2 (= -33 %)
    assert (ppo["initial: ours"], ppo["initial: thesis"]) == ("3.00", "2.72")
    assert (ppo["mass: ours"], ppo["mass: thesis"]) == ("2.00 (-33%)", "3.16 (+16%)")
    assert row(t, "HiPPO random p")["friction: thesis"] == "4.03 (-21%)"


def test_table_2_1_without_transfer_results(tmp_path: Path) -> None:
    """No transfer.json: the final eval return stands in for 'initial' (marked †), the
    perturbation columns are empty."""
    sweep = build_fake_sweep(tmp_path)
    (page,) = write_html_reports([sweep.root], tmp_path / "out")  # no --with
    (t,) = tables(page, "thesis-table21", "SnakeGather")
    ppo = row(t, "Flat PPO")
    assert ppo["initial: ours"] == "2.05†" and ppo["mass: ours"] == "–"
    assert "taskrl transfer RUN_DIR" in page.read_text()
    assert tables(page, "thesis-table22", "SnakeGather")[0][1][3] == "–"


def test_table_2_2_ours_beside_the_thesis(fake_sweep: FakeSweep) -> None:
    (t,) = tables(fake_sweep.html, "thesis-table22", "SnakeGather")
    hippo = row(t, "hippo-snakegather-quick", col=1)
    assert hippo["algorithm (thesis)"] == "HiPPO on random skills"
    assert (hippo["cosine sim.: ours"], hippo["cosine sim.: thesis"]) == ("0.91 ± 0.02",
                                                                          "0.97 ± 0.03")
    assert hippo["seeds with stats"] == "2/2"
    assert len(t) == 3  # the two HiPPO labels; PPO has no skills


def test_metaworld_per_trial_success(fake_sweep: FakeSweep) -> None:
    (train,) = tables(fake_sweep.html, "mw-train", "ML10")
    (test,) = tables(fake_sweep.html, "mw-test", "ML10")
    rewards = row(train, "ml10-rewards-quick")
    assert [rewards[f"trial {i}"].split()[0] for i in (1, 2, 3)] == ["60.0%", "55.0%", "50.0%"]
    assert rewards["all trials [95% CI]"].startswith("60.0%")
    assert rewards["thesis (end of training)"].startswith("≈ 70%")  # thesis 003 §5.2.1
    assert row(test, "ml10-rewards-quick")["thesis (end of training)"].startswith("≈ 30%")
    assert row(test, "ml10-demo-quick")["trial 1"].startswith("50.0%")
    assert row(train, "ml10-demo-quick")["thesis (end of training)"] == "–"  # no number given


def test_manifest_and_runs_listed(fake_sweep: FakeSweep) -> None:
    (m,) = tables(fake_sweep.html, "manifest")
    assert row(m, "backend")["value"] == '"local"'
    (trials,) = tables(fake_sweep.html, "trials")
    assert row(trials, "seed9")["state"] == "failed"
    (runs,) = tables(fake_sweep.html, "runs")
    assert len(runs) == 1 + 25 + 6 + 4 + 1
    assert row(runs, "gh-pointreacher-air-late/seed9")["last eval return"] == "no evaluation yet"


def test_page_is_self_contained(fake_sweep: FakeSweep) -> None:
    page = fake_sweep.html.read_text()
    assert "<script" not in page and "<link" not in page and "<img" not in page
    assert "@import" not in page
    refs = re.findall(r"""(?:src|href)\s*=\s*["']?([^"'\s>]+)""", page)
    assert refs and all(r.startswith("#") for r in refs), [r for r in refs if r[0] != "#"]
    assert all(u.startswith("#") for u in re.findall(r"url\(\s*([^)]+)\)", page))
    assert page.count("<svg") == 6  # 3 return plots, ML10 train + test success, 1 IQM plot
    ids = re.findall(r'\bid="([^"]+)"', page)
    assert len(ids) == len(set(ids))  # several SVGs on one page: no clashing ids


def test_run_dirs_are_left_alone(tmp_path: Path) -> None:
    sweep = build_fake_sweep(tmp_path)

    def snapshot() -> dict[str, tuple[int, int]]:
        return {str(p): (p.stat().st_size, p.stat().st_mtime_ns)
                for p in sweep.root.rglob("*")}

    before = snapshot()
    write_html_reports([sweep.root], tmp_path / "out", [sweep.extra])
    assert snapshot() == before
    with pytest.raises(TaskRLError, match="inside the run directory"):
        write_html_reports([sweep.root], sweep.root / "ml10-demo-quick" / "seed0" / "report")


def test_with_needs_an_existing_path(tmp_path: Path) -> None:
    sweep = build_fake_sweep(tmp_path)
    with pytest.raises(TaskRLError, match="--with"):
        write_html_reports([sweep.root], tmp_path / "out", [tmp_path / "missing.json"])


# ---- the thesis numbers file --------------------------------------------------------------
def _thesis(n: str) -> str:
    found = sorted(PAPERS.glob(f"{n}_*.txt"))
    if not found:
        pytest.skip(f"the thesis text {n}_*.txt is not in {PAPERS} (shared/papers/)")
    return found[0].read_text()


def _numbers(text: str) -> list[float]:
    return [float(x) for x in re.findall(r"[-+]?\d+(?:\.\d+)?", text)]


def test_table_2_1_numbers_are_the_theses() -> None:
    """Each row's values (and % changes) are, in order, the last numbers of one line of the
    thesis 001 text."""
    lines = _thesis("001").splitlines()
    for r in thesis_numbers()["thesis_001_table_2_1"]["rows"]:
        want = [r["initial"]]
        for k in ("mass", "damping", "inertia", "friction"):
            want += [r[k], r["change_pct"][k]]
        assert any(_numbers(line)[-9:] == want for line in lines), r


def test_table_2_2_numbers_are_the_theses() -> None:
    lines = _thesis("001").splitlines()
    for r in thesis_numbers()["thesis_001_table_2_2"]["rows"]:
        want = [*r["cos"], *r["eps"], *r["pi_z"]]
        hits = [line for line in lines if _numbers(line)[-6:] == want]
        assert hits and all(r["algorithm"] in h for h in hits), r


def test_thesis_003_quotes_and_numbers_are_the_theses() -> None:
    text = " ".join(_thesis("003").split())
    for sec in ("thesis_003_fig_5_3", "thesis_003_fig_5_5", "thesis_003_fig_5_6"):
        for r in thesis_numbers()[sec]["rows"]:
            quote = re.sub(r"\[[^\]]*\]", "...", r["quote"])
            for part in (p.strip() for p in quote.split("...")):
                assert not part or part in text, (sec, part)
            for split in ("train", "test"):
                v = r.get(f"{split}_success")
                if v and "value" in v:
                    assert f"about {100 * v['value']:.0f}%" in r["quote"]
                if v and "at_most" in v:
                    assert "more than half" in r["quote"] and v["at_most"] == 0.5


def _listed_page(text: str, kind: str, number: str) -> int:
    """The page the thesis's "List of Figures" / "List of Tables" gives for ``number``."""
    lines = text.splitlines()
    heads = [i for i, line in enumerate(lines) if line.strip() == f"List of {kind}s"]
    assert heads, f"no 'List of {kind}s' heading"
    for i in range(heads[0] + 1, len(lines)):
        if re.match(rf"^{re.escape(number)}\.?\s", lines[i].strip()):
            for entry in lines[i:i + 12]:
                m = re.search(r"\s(\d+)\s*$", entry)
                if m:
                    return int(m.group(1))
    raise AssertionError(f"{kind} {number} is not in the list")


@pytest.mark.parametrize("section", sorted(thesis_numbers()))
def test_cited_pages_are_the_theses(section: str) -> None:
    cite = thesis_numbers()[section]["cite"]
    m = re.match(r"thesis (\d{3}), (Figure|Table) (\d+\.\d+) \(p\. (\d+)\)", cite)
    assert m, cite
    n, kind, number, page = m.groups()
    assert _listed_page(_thesis(n), kind, number) == int(page), cite
