"""Regenerate the results section of docs/study.md from a study's study.json.

Usage (from the repository root)::

    kincal study                                   # the defaults, writes kincal-study/
    python scripts/study_doc.py kincal-study/study.json

Without an argument the default study is run here (about a minute). The section between the
markers of :mod:`kincal.report.markdown` is replaced; tests/test_report.py checks that the
committed file equals what the current code generates.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from kincal._files import write_text
from kincal.report import study_document
from kincal.report.markdown import with_results
from kincal.study import StudyConfig, run_study

DOC = Path(__file__).resolve().parent.parent / "docs" / "study.md"


def main(argv: list[str]) -> int:
    if argv:
        doc = json.loads(Path(argv[0]).read_text(encoding="utf-8"))
    else:
        doc = study_document(run_study(StudyConfig()))
    write_text(DOC, with_results(DOC.read_text(encoding="utf-8"), doc))
    print(f"wrote {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
