"""Reading a JSON file that another stage wrote, with a named error when it is damaged."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from allogrid.errors import AllogridError


def read_json(path: Path, expected: str) -> Any:
    """The parsed content of ``path``; a damaged or unreadable file names itself and ``expected``
    (what the file should be, e.g. "the record of `allogrid sequences`")."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise AllogridError(f"{path} is not valid JSON ({exc}); expected {expected}") from exc
