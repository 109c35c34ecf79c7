"""The bookkeeping both orbit solvers share: one Newton iteration's record and the stop test."""
from __future__ import annotations


def record(history: list, progress: bool, iteration: int, residual: float, update: float,
           tol: float, unknown: str, value: float, unit: str) -> bool:
    """Append one iteration to ``history`` (and print it with ``progress``); True when both
    the scaled residual and the scaled update are at most ``tol``."""
    history.append({"iteration": iteration, "residual": residual, "update": update,
                    unknown: value})
    if progress:
        print(f"  Newton {iteration}: residual {residual:.3e}, update {update:.3e}, "
              f"{unknown} = {value:.10g} {unit}")
    return residual <= tol and update <= tol


def not_converged(what: str, max_iter: int, residual: float, update: float) -> RuntimeError:
    return RuntimeError(f"{what}: Newton did not converge in {max_iter} iterations "
                        f"(residual {residual:.3g}, update {update:.3g})")
