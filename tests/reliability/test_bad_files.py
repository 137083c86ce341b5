"""Bad mission, configuration and Q-table files each get an error naming the file, the
field and what was expected (see bad_files.py for the cases)."""

from __future__ import annotations

from tests.reliability.bad_files import bad_files


def test_every_bad_file_gets_an_error_naming_file_field_and_expectation(tmp_path) -> None:
    results = bad_files(tmp_path)
    assert {r.kind for r in results} == {"mission", "companion config", "simulator config",
                                         "Q-table"}  # fmt: skip
    bad = [(r.kind, r.case, r.message) for r in results if not r.ok]
    assert bad == []
