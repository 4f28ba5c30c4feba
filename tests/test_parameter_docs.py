"""Generated documentation stays in step with the code it describes."""


def test_parameter_docs_match_the_parameter_table():
    """docs/parameters.md is generated from config.py; a stale page is a defect."""
    from pathlib import Path

    from hetfluid_ros.bench.parameter_docs import render

    page = Path(__file__).resolve().parent.parent / "docs" / "parameters.md"
    assert page.read_text() == render(), "regenerate: python -m hetfluid_ros.bench.parameter_docs"
