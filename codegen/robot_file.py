"""Reading a robot description (TOML) into validated :class:`symbolic.ArmParameters`.

Robot files live in ``codegen/robots/<name>.toml``; a scenario names one and may override
its values. This is the only place a robot file is parsed.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

from symbolic.parameters import ArmParameters, ParameterError

__all__ = ["DEFAULT_ROBOT", "ROBOTS_DIR", "bundled_robots", "load_robot", "read_toml", "robot_path"]

ROBOTS_DIR = Path(__file__).resolve().parent / "robots"
#: The robot of a scenario or a command that names none: the paper's arm.
DEFAULT_ROBOT = "arm2r"


def bundled_robots() -> list[str]:
    """Names of the robots shipped in :data:`ROBOTS_DIR`, sorted."""
    return sorted(p.stem for p in ROBOTS_DIR.glob("*.toml"))


def read_toml(path: Path) -> dict:
    """Parse a TOML file; a missing or malformed file raises :class:`ParameterError`."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ParameterError("file", "does not exist", str(path)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError("file", f"is not valid TOML ({exc})", str(path)) from None


def robot_path(name_or_path: str | Path) -> Path:
    """Path of a bundled robot by name (``arm2r``) or a TOML path as given."""
    candidate = Path(name_or_path)
    if candidate.suffix == ".toml":
        return candidate
    return ROBOTS_DIR / f"{name_or_path}.toml"


def load_robot(name_or_path: str | Path = DEFAULT_ROBOT) -> ArmParameters:
    """Load and validate a robot file; errors name the field and the file."""
    path = robot_path(name_or_path)
    data = read_toml(path)
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
        raise ParameterError("name", f"must be a C identifier (it prefixes every generated symbol), got {name!r}",
                             str(path))
    return ArmParameters.from_mapping(data, source=str(path), name=name)
