"""The notebooks: committed without outputs, linked from the README with a Colab badge, and
executed top to bottom in small mode (TDIL_NOTEBOOK_SMALL=1) with nbclient; a cell that
raises fails the test.

Each notebook runs in its own kernel, in a temporary directory (what it writes under runs/
stays there), importing tdil_jax from this checkout. Small-mode sizes are in the notebooks'
own cells; the execution times are printed (pytest -s) and were measured on the 2-core CI
CPU (see notebooks/README.md)."""

import json
import os
import re
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
NB_DIR = ROOT / "notebooks"
NOTEBOOKS = ("01_quickstart", "02_gridworld", "03_sweeps")
COLAB = "https://colab.research.google.com/github/tdil-jax/tdil_jax/blob/main/notebooks/{}.ipynb"
CELL_TIMEOUT_S = 300


def _load(name):
    return json.loads((NB_DIR / f"{name}.ipynb").read_text(encoding="utf-8"))


def test_every_notebook_is_listed():
    assert sorted(p.stem for p in NB_DIR.glob("*.ipynb")) == sorted(NOTEBOOKS)


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_committed_notebook_has_no_outputs(name):
    import nbformat

    nb = nbformat.read(NB_DIR / f"{name}.ipynb", as_version=4)
    nbformat.validate(nb)
    dirty = [i for i, c in enumerate(nb.cells) if c.cell_type == "code"
             and (c.get("outputs") or c.get("execution_count") is not None)]
    assert not dirty, (f"{name}.ipynb: cells {dirty} have outputs or execution counts; strip them "
                       f"(jupyter nbconvert --clear-output --inplace notebooks/{name}.ipynb)")
    assert "widgets" not in nb.metadata


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_has_small_switch_and_guarded_colab_install(name):
    cells = [c for c in _load(name)["cells"] if c["cell_type"] == "code"]
    first = "".join(cells[0]["source"])
    assert 'os.environ.get("TDIL_NOTEBOOK_SMALL") == "1"' in first and "SMALL =" in first
    lines = first.splitlines()
    guard = lines.index('if "google.colab" in sys.modules:')
    install = [i for i, ln in enumerate(lines) if ln.lstrip().startswith("!")]
    assert install == [guard + 1] and lines[guard + 1].startswith("    !pip install")  # Colab only


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_readmes_link_notebook_with_colab_badge(name):
    url = COLAB.format(name)
    for readme in (ROOT / "README.md", NB_DIR / "README.md"):
        text = readme.read_text(encoding="utf-8")
        assert re.search(r"\[!\[Open In Colab\]\([^)]*\)\]\(" + re.escape(url) + r"\)", text), (readme, name)
    assert url in "".join(_load(name)["cells"][0]["source"])  # the notebook's own badge


# What each notebook must have written (relative to its working directory).
ARTIFACTS = {
    "01_quickstart": ("runs/point-demo.npz", "runs/quickstart-point-*/learning_curve.png",
                      "runs/quickstart-point-*/report.json"),
    "02_gridworld": ("runs/gridworld-notebook/reward_maps.png", "runs/gridworld-notebook/policies.png",
                     "runs/gridworld-notebook/expert_proximity.png"),
    "03_sweeps": ("runs/sweep-point-beta-*/report.json", "runs/sweep-point-beta-*/bands_normalized_return.png"),
}


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_executes_in_small_mode(name, tmp_path, monkeypatch):
    import nbformat
    from nbclient import NotebookClient

    monkeypatch.setenv("TDIL_NOTEBOOK_SMALL", "1")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    monkeypatch.setenv("JUPYTER_RUNTIME_DIR", str(tmp_path / "jupyter-runtime"))
    monkeypatch.setenv("IPYTHONDIR", str(tmp_path / "ipython"))
    nb = nbformat.read(NB_DIR / f"{name}.ipynb", as_version=4)
    work = tmp_path / "work"
    work.mkdir()
    client = NotebookClient(nb, timeout=CELL_TIMEOUT_S, kernel_name="python3",
                            resources={"metadata": {"path": str(work)}})
    t0 = time.perf_counter()
    client.execute()  # raises CellExecutionError (with the cell and its traceback) if a cell fails
    wall = time.perf_counter() - t0
    print(f"\n{name}: executed in {wall:.1f} s")

    text = "\n".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs
                     if o.get("output_type") == "stream")
    assert "small mode: True" in text
    for pattern in ARTIFACTS[name]:
        assert list(work.glob(pattern)), f"{name}: nothing matches {pattern} under the notebook's directory"
    if name == "01_quickstart":
        assert "no video: point has no MuJoCo model" in text  # the video cell says why, and goes on
        assert "blind-selection decrease ratio" in text
    if name == "02_gridworld":
        assert re.search(r"all_pairs: D 0\.\d{4}", text)
    if name == "03_sweeps":
        table = json.loads(next(work.glob("runs/sweep-point-beta-*/report.json")).read_text())["table"]
        assert [e["value"] for e in table] == [0.0, 0.9] and all(len(e["runs"]) == 2 for e in table)
