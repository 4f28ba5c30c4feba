"""How every benchmark hands back its result: pretty JSON on stdout, and in a file if asked."""

from __future__ import annotations

import json
from pathlib import Path


def write_result(result: dict, json_path: str | None, echo: bool = True) -> None:
    text = json.dumps(result, indent=2)
    if echo:
        print(text)
    if json_path:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(text + "\n")
