"""Safe evaluation of the parameter rules an FMU declares (see :mod:`cosim.description`).

A rule is a Python-like expression over parameter names: numbers, names,
``+ - * / // % **``, comparisons (chains allowed), ``and``/``or``/``not``,
``abs``/``min``/``max``. Anything else (attribute access, other calls,
subscripts) is refused, so a modelDescription can never run code here.
"""

from __future__ import annotations

import ast
import operator
from typing import Any, Mapping

_BINARY = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv,
           ast.FloorDiv: operator.floordiv, ast.Mod: operator.mod, ast.Pow: operator.pow}
_COMPARE = {ast.Eq: operator.eq, ast.NotEq: operator.ne, ast.Lt: operator.lt, ast.LtE: operator.le,
            ast.Gt: operator.gt, ast.GtE: operator.ge}
_FUNCTIONS = {"abs": abs, "min": min, "max": max}


class RuleError(ValueError):
    """A rule that cannot be evaluated (bad syntax, unknown name, forbidden construct)."""


def evaluate(test: str, values: Mapping[str, Any]) -> bool:
    """Evaluate ``test`` with ``values`` bound to names.

    Raises
    ------
    RuleError
        For syntax outside the allowed subset or a name not in ``values``.
    """
    try:
        tree = ast.parse(test, mode="eval")
    except SyntaxError as exc:
        raise RuleError(f"rule {test!r} is not an expression: {exc.msg}") from None
    return bool(_eval(tree.body, values, test))


def _eval(node: ast.AST, values: Mapping[str, Any], test: str) -> Any:
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float, bool, str)):
        return node.value
    if isinstance(node, ast.Name):
        if node.id not in values:
            raise RuleError(f"rule {test!r} names an unknown parameter {node.id!r}")
        return values[node.id]
    if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
        return _BINARY[type(node.op)](_eval(node.left, values, test), _eval(node.right, values, test))
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd, ast.Not)):
        value = _eval(node.operand, values, test)
        return -value if isinstance(node.op, ast.USub) else (+value if isinstance(node.op, ast.UAdd) else not value)
    if isinstance(node, ast.BoolOp):
        results = (_eval(v, values, test) for v in node.values)
        return all(results) if isinstance(node.op, ast.And) else any(results)
    if isinstance(node, ast.Compare):
        left = _eval(node.left, values, test)
        for op, comparator in zip(node.ops, node.comparators):
            if type(op) not in _COMPARE:
                break
            right = _eval(comparator, values, test)
            if not _COMPARE[type(op)](left, right):
                return False
            left = right
        else:
            return True
    if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in _FUNCTIONS
            and not node.keywords):
        return _FUNCTIONS[node.func.id](*(_eval(a, values, test) for a in node.args))
    raise RuleError(f"rule {test!r}: {type(node).__name__} is not allowed in a rule")
