import json
import subprocess
from datetime import UTC, datetime

import matplotlib.pyplot as plt
import pandas as pd
import pytest

from unav_core.cache import REPO_ROOT
from unav_core.report.figures import save_figure
from unav_core.report.provenance import (
    CURRENT,
    MODIFIED,
    PROVENANCE_FILE,
    STALE,
    UNKNOWN,
    output_status,
    provenance,
    provenance_line,
    read_provenance,
    record_outputs,
)
from unav_core.report.tables import save_table
from unav_core.study.grid.versioning import library_version


def test_provenance_names_the_commit_library_profile_and_utc_date():
    before = datetime.now(UTC).replace(microsecond=0)
    record = provenance("quick")
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True, text=True,
                          check=True).stdout.strip()
    assert record["commit"] == head
    assert isinstance(record["dirty"], bool)
    assert record["library"] == library_version()
    assert record["profile"] == "quick"
    written = datetime.fromisoformat(record["date"])
    assert written.utcoffset().total_seconds() == 0 and before <= written <= datetime.now(UTC)
    line = provenance_line(record)
    assert line.startswith(f"Provenance: commit {head[:12]}") and "profile quick" in line
    assert provenance_line(record | {"dirty": True}).startswith(f"Provenance: commit {head[:12]} (dirty),")
    assert "profile not recorded" in provenance_line(provenance(None))


def test_record_outputs_merges_entries_with_each_files_digest(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.png"
    a.write_text("x\n1\n", encoding="utf-8")
    b.write_bytes(b"\x89PNG fake")
    record_outputs([a], provenance("smoke"))
    record_outputs([b], provenance("quick"))
    records = read_provenance(tmp_path)
    assert set(records) == {"a.csv", "b.png"}
    assert (records["a.csv"]["profile"], records["b.png"]["profile"]) == ("smoke", "quick")
    text = (tmp_path / PROVENANCE_FILE).read_text(encoding="utf-8")
    assert text == json.dumps(records, indent=2, sort_keys=True) + "\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == [PROVENANCE_FILE, "a.csv", "b.png"]  # no temp files
    with pytest.raises(FileNotFoundError, match="c.csv: cannot record"):
        record_outputs([tmp_path / "c.csv"], provenance("smoke"))


def test_output_status_tells_current_stale_modified_and_unknown(tmp_path):
    out = tmp_path / "t.csv"
    out.write_text("x\n1\n", encoding="utf-8")
    record_outputs([out], provenance("quick"))
    record = read_provenance(tmp_path)["t.csv"]
    library = library_version()
    assert output_status(out, record, library) == (CURRENT, "")
    status, detail = output_status(out, record, "0123456789abcdef")
    assert status == STALE and f"written by library {library}" in detail
    assert output_status(out, None, library)[0] == UNKNOWN
    out.write_text("x\n2\n", encoding="utf-8")  # edited by hand after it was recorded
    assert output_status(out, record, library)[0] == MODIFIED


def test_tables_and_figures_record_their_provenance(tmp_path):
    save_table(pd.DataFrame({"a": [1]}), "t", tmp_path, profile="quick")
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    path = save_figure(fig, tmp_path / "figures" / "f.png", profile="quick")
    plt.close(fig)
    tables = read_provenance(tmp_path / "paper_tables")
    assert set(tables) == {"t.csv", "t.md"}
    figures = read_provenance(path.parent)
    assert set(figures) == {"f.png"} and figures["f.png"]["profile"] == "quick"
    assert output_status(path, figures["f.png"], library_version())[0] == CURRENT
    md = (tmp_path / "paper_tables" / "t.md").read_text(encoding="utf-8")
    assert md.rstrip("\n").splitlines()[-1] == provenance_line(tables["t.md"])


def test_malformed_provenance_file_names_the_fix(tmp_path):
    (tmp_path / PROVENANCE_FILE).write_text("[1, 2]", encoding="utf-8")
    with pytest.raises(ValueError, match="must map file names to provenance records; delete it"):
        read_provenance(tmp_path)
    (tmp_path / PROVENANCE_FILE).write_text("{", encoding="utf-8")
    with pytest.raises(ValueError, match="not valid JSON"):
        read_provenance(tmp_path)
    assert read_provenance(tmp_path / "absent") == {}
