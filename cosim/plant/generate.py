"""Text generated from the variable table: the C header of the plant and its modelDescription.xml files.

:func:`c_header` renders ``plant_variables.h``: the ``PlantValues`` struct (members named
like the variables), X-macro lists of the Float64, Int32 and Boolean variables (value
reference, name, member, causality, rule, start) that ``model.c`` expands into its
switch-based get/set, and the packing of ``theta`` and of an obstacle in the order the
generated CasADi functions expect. :func:`model_description` renders the FMI 3.0 or 2.0
XML. Both are pure functions of :func:`cosim.plant.variables.variables`; the build writes
them into ``build/`` (never committed), so the list exists once.

Every FMU is also a source FMU, so a user on another platform (macOS, Windows, aarch64) can
compile its binary: :func:`source_set` names the files of its ``sources/`` folder (flat, so
``sources/`` is the one include directory), :func:`build_description` renders the FMI 3.0
``sources/buildDescription.xml`` and the FMI 2.0 model description lists the C files in
``<SourceFiles>``. The FMI headers are not shipped: the standard has the importer supply them.
"""

from __future__ import annotations

import hashlib
import re
import uuid
import xml.etree.ElementTree as ET
from dataclasses import dataclass

from codegen.robot_file import DEFAULT_ROBOT, load_robot
from symbolic.contact import OBSTACLE_FIELDS
from symbolic.friction import FRICTION_LAYOUT
from symbolic.parameters import FIELDS as LINK_FIELDS
from symbolic.parameters import theta_size

from .variables import RULES, Variable, n_joints, n_obstacles, variables

__all__ = ["DEFINITIONS", "GLUE", "LIBRARIES", "SourceFile", "build_description", "c_header", "instantiation_token",
           "model_description", "model_identifier", "render_model_description", "source_set"]

GLUE = {"3.0": "fmi3.c", "2.0": "fmi2.c"}  # the FMI glue of each version, in cosim/plant/c
# Preprocessor definitions of every build: CasADi's switch that keeps the generated model's functions
# out of a Windows DLL's exports (the FMI functions are the FMU's only interface; no effect elsewhere).
DEFINITIONS = {"STATIC_LINKED": "1"}
# Libraries to link, with why (ld's -l name).
LIBRARIES = {"m": "the C math library (libm; part of the C runtime on macOS and Windows)"}
_C_TYPE = {"Real": "double", "Integer": "int32_t", "Boolean": "bool"}
_FMI3_TYPE = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
_BASE_UNITS = {  # SI exponents of every unit the table uses
    "s": {"s": 1}, "rad": {"rad": 1}, "rad/s": {"rad": 1, "s": -1}, "kg": {"kg": 1}, "m": {"m": 1},
    "kg.m2": {"kg": 1, "m": 2}, "m/s2": {"m": 1, "s": -2}, "N": {"kg": 1, "m": 1, "s": -2},
    "N/m": {"kg": 1, "s": -2}, "N.s/m": {"kg": 1, "s": -1}, "N.m": {"kg": 1, "m": 2, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2}, "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
}
_DESCRIPTION = ("{n}-joint planar arm {robot} with encoders and compliant circular obstacles "
                "(De Luca & Mattone, Sect. V)")


def model_identifier(robot: str = DEFAULT_ROBOT) -> str:
    """FMI model identifier (and FMU file stem) of ``robot``'s plant (a name or a robot file): ``<name>_plant``."""
    return f"{load_robot(robot).name}_plant"


def instantiation_token(robot: str = DEFAULT_ROBOT) -> str:
    """FMI 3 instantiationToken / FMI 2 guid: changes whenever the variable table does."""
    digest = hashlib.sha256(repr(variables(robot)).encode()).hexdigest()
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"sensorless:{model_identifier(robot)}:{digest}")) + "}"


@dataclass(frozen=True)
class SourceFile:
    """One file of an FMU's ``sources/`` folder.

    Attributes
    ----------
    name : str
        File name inside ``sources/`` (no directory).
    origin : str
        Where the build takes it from: ``"c"`` (hand-written, ``cosim/plant/c``), ``"generated"``
        (CasADi's C in ``generated/``) or ``"build"`` (written by the build from the variable table).
    compiled : bool
        Whether it is a translation unit (else a header).
    """

    name: str
    origin: str
    compiled: bool


def source_set(fmi_version: str, robot: str = DEFAULT_ROBOT) -> tuple[SourceFile, ...]:
    """The files that compile into ``robot``'s FMU of ``fmi_version``: exactly what ``sources/`` holds."""
    if fmi_version not in GLUE:
        raise ValueError(f"fmi_version must be one of {sorted(GLUE)}, got {fmi_version!r}")
    return (SourceFile("model.c", "c", True), SourceFile("plant_core.c", "c", True),
            SourceFile(GLUE[fmi_version], "c", True), SourceFile(f"{robot}_model.c", "generated", True),
            SourceFile("model.h", "c", False), SourceFile("plant_variables.h", "build", False),
            SourceFile(f"{robot}_model.h", "generated", False))


def build_description(robot: str = DEFAULT_ROBOT) -> str:
    """Text of the FMI 3.0 ``sources/buildDescription.xml`` of ``robot``'s plant: C99 sources, the
    definitions of :data:`DEFINITIONS`, ``sources/`` itself as include directory, :data:`LIBRARIES`."""
    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    config = ET.SubElement(root, "BuildConfiguration", {"modelIdentifier": model_identifier(robot)})
    files = ET.SubElement(config, "SourceFileSet", {"language": "C99"})
    for f in source_set("3.0", robot):
        if f.compiled:
            ET.SubElement(files, "SourceFile", {"name": f.name})
    for name, value in DEFINITIONS.items():
        ET.SubElement(files, "PreprocessorDefinition", {"name": name, "value": value})
    ET.SubElement(files, "IncludeDirectory", {"name": "."})
    for name, why in LIBRARIES.items():
        ET.SubElement(config, "Library", {"name": name, "external": "true", "description": why})
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _c_value(v: Variable) -> str:
    if v.type == "Boolean":
        return "true" if v.start else "false"
    if v.type == "Integer":
        return str(int(v.start or 0))
    return repr(float(v.start or 0.0))


def _xml_value(v: Variable) -> str:
    if v.type == "Boolean":
        return "true" if v.start else "false"
    return str(int(v.start)) if v.type == "Integer" else repr(float(v.start))


def _struct(vs: tuple[Variable, ...]) -> list[str]:
    """Members of ``PlantValues``: nested anonymous structs and arrays read off the names."""
    tree: dict = {}
    for v in vs:
        node, parts = tree, v.c_field.split(".")
        for depth, part in enumerate(parts):
            key, index = re.fullmatch(r"(\w+)(?:\[(\d+)\])?", part).groups()
            leaf = depth == len(parts) - 1
            entry = node.setdefault(key, {"dim": 0, "sub": _C_TYPE[v.type] if leaf else {}})
            if index is not None:
                entry["dim"] = max(entry["dim"], int(index) + 1)
            if not leaf:
                node = entry["sub"]

    def render(node: dict, indent: str) -> list[str]:
        lines = []
        for key, entry in node.items():
            dim = f"[{entry['dim']}]" if entry["dim"] else ""
            if isinstance(entry["sub"], str):
                lines.append(f"{indent}{entry['sub']} {key}{dim};")
            else:
                lines += [f"{indent}struct {{", *render(entry["sub"], indent + "    "), f"{indent}}} {key}{dim};"]
        return lines

    return render(tree, "    ")


def _xmacro(macro: str, vs: list[Variable]) -> list[str]:
    lines = [f"#define {macro}(X) \\"]
    for v in vs:
        lines.append(f"    X({v.vr}, \"{v.name}\", {v.c_field}, PLANT_{v.causality.upper()}, "
                     f"{RULES[v.rule][0]}, {_c_value(v)}) \\")
    return [*lines, "    /* end */"]


def c_header(robot: str = DEFAULT_ROBOT) -> str:
    """Text of ``plant_variables.h`` for ``robot``'s plant (also binds model.c to its generated model)."""
    vs, n, name = variables(robot), n_joints(robot), load_robot(robot).name
    theta = [f"(v)->{f}[{i}]" for f in LINK_FIELDS for i in range(n)] + ["(v)->g0"]
    if len(theta) != theta_size(n):
        raise ValueError(f"theta packing has {len(theta)} entries, symbolic.parameters expects {theta_size(n)}")
    obstacle = [f"(o)->{f}" for f in OBSTACLE_FIELDS]
    friction = [f"(v)->{f}[{i}]" for f in ("friction_viscous", "friction_coulomb") for i in range(n)]
    friction.append("(v)->friction_velocity")
    lines = [
        f"/* Variables of the {model_identifier(robot)} FMU, written by cosim.plant.build from "
        "cosim/plant/variables.py;",
        " * do not edit. X(vr, name, member, causality, rule, start) lists drive model.c's get/set. */",
        "#ifndef PLANT_VARIABLES_H",
        "#define PLANT_VARIABLES_H",
        "#include <stdbool.h>",
        "#include <stdint.h>",
        f'#include "{name}_model.h"',
        f"#define PLANT_MODEL_IDENTIFIER \"{model_identifier(robot)}\"",
        f"#define PLANT_N {n} /* joints */",
        f"#define PLANT_FN(f) {name}_##f /* the robot's generated model functions */",
        f"#define PLANT_INSTANTIATION_TOKEN \"{instantiation_token(robot)}\"",
        f"#define PLANT_N_OBSTACLES {n_obstacles()}",
        "#define PLANT_ENGINE_STATE_SIZE 0 /* the state is all in the values */",
        "typedef struct {",
        *_struct(vs),
        "} PlantValues;",
        "/* theta = [m_i, l_i, I_i, h_i, g0] of symbolic.parameters */",
        f"#define PLANT_THETA(v) {{{', '.join(theta)}}}",
        "/* obstacle = [c_x, c_y, rho, K_c, D_c] of symbolic.contact */",
        f"#define PLANT_OBSTACLE(o) {{{', '.join(obstacle)}}}",
        f"#define PLANT_OBSTACLE_SIZE {len(obstacle)}",
        f"/* friction = {FRICTION_LAYOUT} of symbolic.friction */",
        f"#define PLANT_FRICTION(v) {{{', '.join(friction)}}}",
    ]
    for kind, macro in (("Real", "PLANT_FLOAT64"), ("Integer", "PLANT_INT32"), ("Boolean", "PLANT_BOOLEAN")):
        lines += _xmacro(macro, [v for v in vs if v.type == kind])
    return "\n".join([*lines, "#endif", ""])


def _attributes(v: Variable) -> tuple[dict, dict]:
    """(variable attributes, type attributes); FMI 3 puts both on one element."""
    var = {"name": v.name, "valueReference": str(v.vr), "causality": v.causality, "variability": v.variability}
    if v.initial:
        var["initial"] = v.initial
    var["description"] = v.description
    typ = {}
    if v.unit:
        typ["unit"] = v.unit
    if v.start is not None:
        typ["start"] = _xml_value(v)
    if RULES[v.rule][1] is not None:
        typ["min"] = RULES[v.rule][1]
    return var, typ


def model_description(fmi_version: str, robot: str = DEFAULT_ROBOT) -> str:
    """Text of modelDescription.xml of ``robot``'s plant for ``fmi_version`` ``"3.0"`` or ``"2.0"``."""
    if fmi_version not in ("3.0", "2.0"):
        raise ValueError(f"fmi_version must be '3.0' or '2.0', got {fmi_version!r}")
    compiled = [f.name for f in source_set(fmi_version, robot) if f.compiled]
    return render_model_description(fmi_version, variables(robot), model_identifier(robot),
                                    _DESCRIPTION.format(n=n_joints(robot), robot=load_robot(robot).name),
                                    instantiation_token(robot), compiled)


def render_model_description(fmi_version: str, vs: tuple[Variable, ...], ident: str, description: str, token: str,
                             sources: list[str]) -> str:
    """modelDescription.xml of a plant FMU (either engine) with variables ``vs``, model identifier
    ``ident`` and instantiation token ``token``; FMI 2.0 lists ``sources`` (C files; none: a binary FMU)."""
    fmi3 = fmi_version == "3.0"
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": fmi_version, "modelName": ident, "description": description,
        ("instantiationToken" if fmi3 else "guid"): token,
        "generationTool": "sensorless cosim.plant.build", "variableNamingConvention": "structured",
        **({} if fmi3 else {"numberOfEventIndicators": "0"}),
    })
    cs = {"modelIdentifier": ident, "canHandleVariableCommunicationStepSize": "true"}
    if fmi3:
        cs |= {"canGetAndSetFMUState": "true", "canSerializeFMUState": "true", "hasEventMode": "false"}
    else:
        cs |= {"canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true"}
    cs_el = ET.SubElement(root, "CoSimulation", cs)
    if not fmi3 and sources:  # FMI 2.0 lists the sources here (FMI 3.0 in sources/buildDescription.xml)
        files = ET.SubElement(cs_el, "SourceFiles")
        for name in sources:
            ET.SubElement(files, "File", {"name": name})
    units = ET.SubElement(root, "UnitDefinitions")
    for unit in sorted({v.unit for v in vs if v.unit}):
        ET.SubElement(ET.SubElement(units, "Unit", {"name": unit}), "BaseUnit",
                      {k: str(e) for k, e in _BASE_UNITS[unit].items()})
    cats = ET.SubElement(root, "LogCategories")
    ET.SubElement(cats, "Category", {"name": "logStatusError", "description": "errors: bad values, wrong calls"})
    ET.SubElement(cats, "Category", {"name": "logStatusWarning", "description": "warnings (e.g. the physics engine's)"})
    ET.SubElement(cats, "Category", {"name": "logEvents", "description": "initialisation, reset"})
    ET.SubElement(root, "DefaultExperiment", {"startTime": "0", "stopTime": "10", "stepSize": "0.001"})
    mv = ET.SubElement(root, "ModelVariables")
    for v in vs:
        var, typ = _attributes(v)
        if fmi3:
            ET.SubElement(mv, _FMI3_TYPE[v.type], var | typ)
        else:
            ET.SubElement(ET.SubElement(mv, "ScalarVariable", var), v.type, typ)
    ms = ET.SubElement(root, "ModelStructure")
    outputs = [v for v in vs if v.causality == "output"]
    # No output depends directly on an input (no feedthrough); initial values depend on parameters.
    if fmi3:
        for v in outputs:
            ET.SubElement(ms, "Output", {"valueReference": str(v.vr), "dependencies": ""})
        for v in outputs:
            ET.SubElement(ms, "InitialUnknown", {"valueReference": str(v.vr)})
    else:
        index = {v.vr: i for i, v in enumerate(vs, start=1)}
        out_el, init_el = ET.SubElement(ms, "Outputs"), ET.SubElement(ms, "InitialUnknowns")
        for v in outputs:
            ET.SubElement(out_el, "Unknown", {"index": str(index[v.vr]), "dependencies": ""})
            ET.SubElement(init_el, "Unknown", {"index": str(index[v.vr])})
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
