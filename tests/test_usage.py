"""Usage errors are reported once, before anything is read (exit 2)."""

from __future__ import annotations

import pytest

from citymesh_seg.api import segment_files
from citymesh_seg.cli import main


@pytest.mark.parametrize(
    "args, words",
    [
        (["--k", "0"], "k must be an integer >= 1"),
        (["--k", "-1"], "k must be an integer >= 1"),
        (["--param", "n_segments=0"], "n_segments"),
        (["--method", "planar", "--k", "3"], "does not take a number of segments"),
    ],
)
def test_cli_usage_errors_before_reading(sample_dir, tmp_path, capsys, args, words):
    # a missing input beside the good one: if anything were read first, it would be reported
    missing = tmp_path / "missing.gml"
    out = tmp_path / "o.gpkg"
    assert main(["segment", str(sample_dir / "neighbourhood.gml"), str(missing), "-o", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert err.count(words) == 1 and "missing.gml" not in err and not out.exists()


@pytest.mark.parametrize("k", [2.5, True, "a", 0])
def test_api_k_is_checked(sample_dir, k):
    with pytest.raises(ValueError, match=r"\bk must be an integer"):
        segment_files([sample_dir / "neighbourhood.gml"], k=k)


def test_unknown_reader_option_is_refused_before_reading(sample_dir):
    from citymesh_seg.io import read

    with pytest.raises(ValueError, match="unknown reader option lodd"):
        list(read(sample_dir / "neighbourhood.gml", lodd=2))
    with pytest.raises(ValueError, match="unknown reader option"):
        segment_files([sample_dir / "neighbourhood.gml"], reader_options={"skip_mising": True})
    # an option of another format's reader is accepted (one run, many formats)
    assert len(list(read(sample_dir / "neighbourhood.gml", missing="skip", split="node"))) == 15
