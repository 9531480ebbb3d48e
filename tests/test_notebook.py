"""docs/notebook.ipynb executed in a real Jupyter kernel (nbclient): a small
study run, summarised and drawn, its figures inline, and plain matplotlib
still inline after quadsmc drew (quadsmc never touches the backend)."""
import base64
import os
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

NOTEBOOK = Path(__file__).resolve().parents[1] / "docs" / "notebook.ipynb"
PNG = b"\x89PNG\r\n\x1a\n"


def _cell(nb, text):
    """The one code cell whose source contains ``text``."""
    found = [c for c in nb.cells if c.cell_type == "code" and text in c.source]
    assert len(found) == 1, (text, len(found))
    return found[0]


def _pngs(cell) -> list[bytes]:
    """The image/png outputs of a cell, decoded."""
    return [base64.b64decode(o["data"]["image/png"]) for o in cell.outputs
            if "data" in o and "image/png" in o["data"]]


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    import nbclient
    import nbformat
    nb = nbformat.read(NOTEBOOK, as_version=4)
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}   # the kernel's own default
    env["PYTHONPATH"] = os.pathsep.join([str(NOTEBOOK.parents[1]), env.get("PYTHONPATH", "")])
    client = nbclient.NotebookClient(nb, timeout=900, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path_factory.mktemp("nb"))}})
    client.execute(env=env)
    return nb


def test_the_notebook_runs_without_an_error_or_a_widget_warning(executed):
    for c in executed.cells:
        if c.cell_type != "code":
            continue
        assert not [o for o in c.outputs if o["output_type"] == "error"], c.source
        for o in c.outputs:
            if o["output_type"] == "stream" and o["name"] == "stderr":
                assert "ipywidgets" not in o["text"], o["text"]


def test_progress_is_a_line_updated_in_place(executed):
    run = _cell(executed, "quadsmc.run(df, progress=True)")
    html = [o["data"]["text/html"] for o in run.outputs if "data" in o and "text/html" in o["data"]]
    assert any("<progress" in h for h in html), run.outputs


def test_summary_and_trajectory_show_as_html(executed):
    summary = _cell(executed, "summary = quadsmc.summarize(out)")
    html = summary.outputs[-1]["data"]["text/html"]
    assert "64 samples" in html and "rates" in html and "drivers" in html
    assert "Wilson" in html
    traj = _cell(executed, "traj = quadsmc.simulate(")
    html = traj.outputs[-1]["data"]["text/html"]
    assert "ran to the horizon" in html and "settling" in html


def test_quadsmc_figures_and_later_plain_matplotlib_are_inline_images(executed):
    many = _cell(executed, "figs = quadsmc.plot(out, bins=4)")
    names = eval(many.outputs[-1]["data"]["text/plain"])      # the list of figure names
    assert "drivers" in names and "histograms" in names
    assert any(n.startswith("success-") for n in names)
    for text in ('figs["drivers"]', 'traj.plot("fig04_roll_output")',
                 "plt.show()"):
        pngs = _pngs(_cell(executed, text))
        assert len(pngs) == 1 and pngs[0].startswith(PNG) and len(pngs[0]) > 5000, text
    last = _cell(executed, "plt.show()")
    printed = "".join(o.get("text", "") for o in last.outputs if o["output_type"] == "stream")
    assert "inline" in printed.lower(), printed          # the backend is the notebook's
