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

__all__ = ["fuse", "io_names", "velocity_estimate"]

#: The observer's inputs under the names the step's other members give them (the reading ``q``,
#: the torque and the residual of the last sample).
_OBSERVER_NAMES = {"q_meas": "q", "tau": "tau_prev", "r": "r_prev"}


def velocity_estimate(observer: ca.Function, name: str) -> ca.Function:
    """The observer as the step's first member: ``v`` (rad/s), the velocity the later members read.

    ``v`` is the observer's ``v_hat_next`` when the input ``observe`` is 1, else the input
    ``v_given`` (the estimate the controller layer computed itself: another estimator, or the
    observer evaluated on its own for a threshold that needs ``v`` first), selected exactly (CasADi's
    ``if_else``, no arithmetic on the value). ``q_hat_next`` (rad) is the observer's.
    """
    names = [_OBSERVER_NAMES.get(observer.name_in(i), observer.name_in(i)) for i in range(observer.n_in())]
    ins = [ca.SX.sym(key, observer.sparsity_in(i)) for i, key in enumerate(names)]
    q_hat_next, v_hat_next = observer.call(ins)
    v_given, observe = ca.SX.sym("v_given", observer.sparsity_out(1)), ca.SX.sym("observe")
    v = ca.if_else(observe, v_hat_next, v_given)
    return ca.Function(name, [*ins, v_given, observe], [q_hat_next, v], [*names, "v_given", "observe"],
                       ["q_hat_next", "v"])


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
