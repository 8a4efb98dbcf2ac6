"""Reading a robot description (TOML) into validated :class:`symbolic.ArmParameters`.

Robot files live in ``codegen/robots/<name>.toml``; a scenario names one and may override
its values. This is the only place a robot file is parsed.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from symbolic.parameters import ArmParameters, ParameterError

__all__ = ["ROBOTS_DIR", "load_robot", "read_toml", "robot_path"]

ROBOTS_DIR = Path(__file__).resolve().parent / "robots"


def read_toml(path: Path) -> dict:
    """Parse a TOML file; a missing, unreadable or malformed file raises :class:`ParameterError`."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ParameterError("file", "does not exist", str(path)) from None
    except IsADirectoryError:
        raise ParameterError("file", "is a folder, not a TOML file", str(path)) from None
    except OSError as exc:
        raise ParameterError("file", f"cannot be read ({exc.strerror or exc})", str(path)) from None
    except UnicodeDecodeError as exc:  # TOML is UTF-8; a Latin-1 file fails here
        raise ParameterError("file", f"is not UTF-8 text (TOML must be): byte {exc.start} is "
                             f"0x{exc.object[exc.start]:02x}", str(path)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError("file", f"is not valid TOML ({exc})", str(path)) from None


def robot_path(name_or_path: str | Path) -> Path:
    """Path of a bundled robot by name (``arm2r``) or a TOML path as given."""
    candidate = Path(name_or_path)
    if candidate.suffix == ".toml":
        return candidate
    return ROBOTS_DIR / f"{name_or_path}.toml"


def load_robot(name_or_path: str | Path = "arm2r") -> ArmParameters:
    """Load and validate a robot file; errors name the field and the file."""
    path = robot_path(name_or_path)
    data = read_toml(path)
    return ArmParameters.from_mapping(data, source=str(path), name=data.get("name", path.stem))
