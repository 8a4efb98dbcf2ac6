"""One controller step from several generated laws: their composition as a single CasADi function.

The controller layer calls a robot's laws once per sample, each a separate generated function,
and each recomputes what the others compute at the same point (sin/cos of q, M(q), c(q, v)).
Composed into one SX function with common-subexpression elimination they share it: for the 2R
arm the residual, eq. (8), computed torque, the hybrid law and both contact estimates take 329
operations together against 816 apart (:func:`cosim.bench.controller.flop_count`).

The composition is by name. Members are taken in order; an input of a member is the latest
output of that name of a member before it (the residual's ``r`` feeds eq. (8), the hybrid law
and the contact estimates) and otherwise an input of the step of that name (``q``, ``theta`` ...,
one input however many members read it). Every output of every member is an output of the step,
named ``<member>_<output>`` (``hybrid_torque_tau``). So adding a member is adding its name to the
list (:data:`codegen.generate.FUSED_STEP`); the controller layer then reads its outputs by name.

θ stays an input (model mismatch, identified models); ``fold`` substitutes given values for it
instead, so that CasADi folds every constant of the model (an embedded build of a known arm).
"""

from __future__ import annotations

import casadi as ca

__all__ = ["collision_threshold", "fuse", "io_names", "selecting", "velocity_estimate"]


def selecting(law: ca.Function, name: str, chosen: str, given: str, flag: str,
              rename: dict[str, str] | None = None) -> ca.Function:
    """``law`` as a member of the step whose output ``chosen`` is the law's when the input ``flag`` is 1,
    else the input ``given`` (the value the controller layer has already), selected exactly (CasADi's
    ``if_else``: no arithmetic on the value, a non-finite unselected branch is not propagated).

    ``rename`` maps the law's input and output names to the step's; ``given`` is a new input unless
    the law has an input of that name.
    """
    rename = rename or {}
    ins = {rename.get(law.name_in(i), law.name_in(i)): ca.SX.sym(rename.get(law.name_in(i), law.name_in(i)),
                                                                 law.sparsity_in(i)) for i in range(law.n_in())}
    outs = dict(zip((rename.get(law.name_out(i), law.name_out(i)) for i in range(law.n_out())),
                    law.call(list(ins.values())), strict=True))
    if given not in ins:
        ins[given] = ca.SX.sym(given, outs[chosen].sparsity())
    ins[flag] = ca.SX.sym(flag)
    outs[chosen] = ca.if_else(ins[flag], outs[chosen], ins[given])
    return ca.Function(name, list(ins.values()), list(outs.values()), list(ins), list(outs))


def velocity_estimate(observer: ca.Function, name: str) -> ca.Function:
    """The observer as the step's first member: ``v`` (rad/s), the velocity the later members read, is the
    observer's ``v_hat_next`` when ``observe`` is 1, else ``v_given`` (the estimate the controller layer
    computed itself: another estimator); ``q_hat_next`` (rad) is the observer's. Its inputs take the
    names the later members give them (the reading ``q``, the last sample's torque and residual)."""
    return selecting(observer, name, "v", "v_given", "observe",
                     {"q_meas": "q", "tau": "tau_prev", "r": "r_prev", "v_hat_next": "v"})


def collision_threshold(law: ca.Function, name: str) -> ca.Function:
    """The dynamic threshold law as a member: ``threshold`` (N m), what eq. (8) and the contact estimate
    read, is the law's at the step's ``v`` when ``dynamic`` is 1, else the fixed ``threshold0``."""
    return selecting(law, name, "threshold", "threshold0", "dynamic")


def fuse(name: str, members: list[ca.Function], fold: dict | None = None) -> ca.Function:
    """The members composed into one function ``name`` (see the module docstring).

    Parameters
    ----------
    members : list of (str, casadi.Function)
        ``(short name, function)`` in evaluation order; the short name (the law's name without
        the robot prefix) prefixes the member's output names.
    fold : dict, optional
        Input name -> numeric value: these inputs stay in the signature (the C caller is unchanged)
        but the values are substituted, so their expressions are constant-folded.
    """
    fold = fold or {}
    env: dict[str, ca.SX] = {}
    inputs: dict[str, ca.SX] = {}
    outputs: dict[str, ca.SX] = {}
    for short, f in members:
        args = []
        for i in range(f.n_in()):
            key = f.name_in(i)
            if key not in env:
                inputs[key] = ca.SX.sym(key, f.sparsity_in(i))
                env[key] = ca.SX(ca.DM(fold[key])) if key in fold else inputs[key]
            args.append(env[key])
        for i, value in enumerate(f.call(args)):
            env[f.name_out(i)] = value
            outputs[f"{short}_{f.name_out(i)}"] = value
    return ca.Function(name, list(inputs.values()), list(outputs.values()), list(inputs), list(outputs),
                       {"cse": True})


def io_names(f: ca.Function) -> tuple[list[str], list[str]]:
    """The input and output names of ``f``, in order (the C index macros of the step)."""
    return [f.name_in(i) for i in range(f.n_in())], [f.name_out(i) for i in range(f.n_out())]
