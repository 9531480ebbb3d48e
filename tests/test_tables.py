"""Terminal tables never cut a value: at 80, 100 and 120 columns (a terminal
forced with COLUMNS) every cell of the table is printed whole, with no
ellipsis, however wide the table."""
import re

import pytest

from quadsmc import console

ANSI = re.compile(r"\x1b\[[0-9;]*m")
WIDTHS = (80, 100, 120)


@pytest.fixture
def terminal(monkeypatch, capsys):
    """print(width) -> what console.table printed on a terminal that wide."""
    monkeypatch.setattr(console, "is_tty", lambda err=False: True)
    monkeypatch.setenv("NO_COLOR", "1")

    def at(width, columns, rows, **kw):
        monkeypatch.setenv("COLUMNS", str(width))
        capsys.readouterr()
        console.table(columns, rows, **kw)
        return ANSI.sub("", capsys.readouterr().out)
    return at


ROWS = [["ntsmc_no_observer", "100", "4.4712e-05", "0.000412345", "54.3% [51.2, 57.4]",
         "do_ntsmc_with_a_long_label", "1.23456e+03", "12.3456 s"],
        ["do_ntsmc", "100", "9.87e-07", "0.0004", "0.0% [0.0, 3.7]", "pid", "inf", "—"]]
COLUMNS = ["control.kind", "n", "p50 rms_e_late_roll", "p50 rms_pos_e_late",
           "success [95 % CI]", "other label", "max_rotor_speed", "settling"]


@pytest.mark.parametrize("width", WIDTHS)
def test_a_wide_table_keeps_every_value_whole(terminal, width):
    out = terminal(width, COLUMNS, ROWS, units=["", "", "rad", "m", "", "", "rad/s", ""])
    assert "…" not in out
    for row in ROWS:
        for cell in row:
            assert cell in out, (width, cell, out)
    assert max(len(line) for line in out.splitlines()) <= width


@pytest.mark.parametrize("width", WIDTHS)
def test_a_table_that_fits_stays_a_table(terminal, width):
    rows = [["roll", "0.5 s"], ["alt", "4.49 s"]]
    out = terminal(width, ["channel", "settling"], rows)
    lines = out.splitlines()
    assert any("roll" in ln and "0.5 s" in ln for ln in lines)      # one row per line
    assert "…" not in out


def test_summarize_by_controller_at_80_columns(terminal, monkeypatch, tmp_path):
    """The README's grouped summary at 80 columns: controller labels and
    intervals whole (the issue saw ``ntsmc_no_obser…`` and intervals wrapped)."""
    import json

    import pandas as pd
    from typer.testing import CliRunner

    import quadsmc
    from quadsmc.cli import app
    from quadsmc.cli.tables import _fmt_rate
    df = pd.DataFrame({"control.kind": ["do_ntsmc", "ntsmc_no_observer", "linear_smc", "pid"] * 3,
                       "dist.roll.amplitude": [0.5] * 4 + [3.0] * 4 + [6.0] * 4,
                       "sim.horizon": 2.0})
    f = quadsmc.save(quadsmc.run(df), tmp_path / "c.parquet")
    runner = CliRunner()
    data = json.loads(runner.invoke(app, ["summarize", str(f), "--by", "control.kind",
                                          "--json"]).stdout)
    monkeypatch.setenv("COLUMNS", "80")
    r = runner.invoke(app, ["summarize", str(f), "--by", "control.kind"])
    assert r.exit_code == 0, r.output
    out = ANSI.sub("", r.stdout)
    assert "…" not in out
    for row in data["rates"]:
        assert row["control.kind"] in out
        assert _fmt_rate(row["success_rate"], row["success_ci_lo"], row["success_ci_hi"]) in out
