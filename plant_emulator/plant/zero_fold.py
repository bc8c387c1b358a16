"""Exact specialization of generated model code for inputs that are zero (pure, import time).

``controller/_model_generated.py`` is straight-line code (assignments, then one return)
written by ``tools/derive_model.py``.  :func:`specialize_zero` rewrites one of its
functions for some of its inputs held at 0 (e.g. the vehicle rates ``p, q, r`` and their
derivatives on a still case): every term that is a product with a zero drops out, and so
does every assignment no longer used.  The rewrite keeps the order of every remaining
operation, so it computes the same floats as the original fed with zeros:

* ``x * 0``, ``0 * x``, ``0 / x``, ``0 ** n`` (n > 0) are 0 for every finite x;
* ``x + 0``, ``0 + x``, ``x - 0`` are exactly x, ``0 - x`` exactly -x (IEEE 754: adding a
  zero is exact), so a sum ``a + Z + c``, evaluated as ``(a + Z) + c``, becomes ``a + c``
  with the same rounding.

The only possible difference is the sign of an exact zero result (``0.0 - 0.0`` is
+0.0, ``-(0.0)`` is -0.0), which no later addition can turn into a different non-zero
value.  ``plant_emulator.plant.dynamics`` uses it for the still-vehicle right-hand side;
``tests/test_plant.py`` checks the bits against the original on random states.
"""

from __future__ import annotations

import ast
import inspect
import math
import textwrap
from collections.abc import Callable, Iterable
from typing import Any

_ZERO = object()  # marker: the expression is exactly 0 (either sign)


def _fold(node: ast.expr, zeros: set[str]) -> ast.expr | object:
    """`node` with every zero term removed, or _ZERO if it is exactly zero."""
    if isinstance(node, ast.Name):
        return _ZERO if node.id in zeros else node
    if isinstance(node, ast.Constant):
        return _ZERO if node.value == 0 and not isinstance(node.value, bool) else node
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
        operand = _fold(node.operand, zeros)
        return _ZERO if operand is _ZERO else ast.UnaryOp(op=node.op, operand=operand)
    if isinstance(node, ast.BinOp):
        left, right = _fold(node.left, zeros), _fold(node.right, zeros)
        op = node.op
        if isinstance(op, ast.Mult):
            if left is _ZERO or right is _ZERO:
                return _ZERO
        elif isinstance(op, ast.Div):
            if right is _ZERO:
                raise ZeroDivisionError("specialize_zero: division by a zero input")
            if left is _ZERO:
                return _ZERO
        elif isinstance(op, ast.Pow):
            if left is _ZERO and isinstance(right, ast.Constant) and right.value > 0:
                return _ZERO
            if left is _ZERO or right is _ZERO:
                raise ValueError("specialize_zero: 0 ** x with x not a positive constant")
        elif isinstance(op, ast.Add):
            if left is _ZERO:
                return right
            if right is _ZERO:
                return left
        elif isinstance(op, ast.Sub):
            if right is _ZERO:
                return left
            if left is _ZERO:
                return ast.UnaryOp(op=ast.USub(), operand=right)
        if left is _ZERO or right is _ZERO:
            raise ValueError(f"specialize_zero: cannot fold {ast.unparse(node)}")
        return ast.BinOp(left=left, op=op, right=right)
    if isinstance(node, ast.Call):
        args = [_fold(a, zeros) for a in node.args]
        if any(a is _ZERO for a in args):
            raise ValueError(f"specialize_zero: a zero argument to {ast.unparse(node.func)}")
        return ast.Call(func=node.func, args=args, keywords=node.keywords)
    if isinstance(node, ast.Tuple):
        elts = [_fold(e, zeros) for e in node.elts]
        return ast.Tuple(
            elts=[ast.Constant(0.0) if e is _ZERO else e for e in elts], ctx=ast.Load()
        )
    raise ValueError(f"specialize_zero: unsupported expression {ast.unparse(node)}")


def _names(node: ast.AST) -> set[str]:
    return {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}


def _target_names(target: ast.expr) -> list[str]:
    if isinstance(target, ast.Name):
        return [target.id]
    if isinstance(target, ast.Tuple) and all(isinstance(e, ast.Name) for e in target.elts):
        return [e.id for e in target.elts]  # type: ignore[attr-defined]
    raise ValueError(f"specialize_zero: unsupported target {ast.unparse(target)}")


def specialize_source(func: Callable[..., Any], zero_args: Iterable[str], name: str) -> str:
    """The source of `func` specialized for the arguments `zero_args` all zero (see
    :func:`specialize_text`)."""
    return specialize_text(textwrap.dedent(inspect.getsource(func)), zero_args, name)


def specialize_text(source: str, zero_args: Iterable[str], name: str) -> str:
    """The function defined by `source`, specialized for `zero_args` all zero, as text.

    It must be straight-line: a docstring, assignments, one ``return``.  A zero argument
    is a number or a tuple of numbers; a statement ``a, b, c = w`` that unpacks a zero
    argument ``w`` makes ``a, b, c`` zero from there on (the generated code reuses names:
    ``q`` is the joint angles, then the vehicle rate q).  The specialized function keeps
    the signature and ignores `zero_args`.
    """
    zero_args = set(zero_args)
    tree = ast.parse(source)
    fdef = tree.body[0]
    if not isinstance(fdef, ast.FunctionDef):
        raise ValueError("specialize_zero: not a function")
    zeros: set[str] = set(zero_args)
    body: list[ast.stmt] = []
    for stmt in fdef.body:
        if isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant):
            continue  # docstring
        if isinstance(stmt, ast.Assign) and len(stmt.targets) == 1:
            targets = _target_names(stmt.targets[0])
            if isinstance(stmt.value, ast.Name) and stmt.value.id in zero_args:
                zeros.update(targets)  # unpacking a zero vector
                continue
            value = _fold(stmt.value, zeros)
            if value is _ZERO:
                zeros.update(targets)
                continue
            zeros.difference_update(targets)  # a name reused for something non-zero
            body.append(ast.Assign(targets=stmt.targets, value=value, lineno=0))
        elif isinstance(stmt, ast.Return) and stmt.value is not None:
            value = _fold(stmt.value, zeros)
            body.append(ast.Return(value=ast.Constant(0.0) if value is _ZERO else value))
        else:
            raise ValueError(f"specialize_zero: unsupported statement {ast.unparse(stmt)}")
    # drop assignments nobody reads any more (backwards liveness)
    live: set[str] = set()
    kept: list[ast.stmt] = []
    for stmt in reversed(body):
        if isinstance(stmt, ast.Assign):
            targets = _target_names(stmt.targets[0])
            if not live.intersection(targets):
                continue
            live.difference_update(targets)
            live |= _names(stmt.value)
        else:
            live |= _names(stmt)
        kept.append(stmt)
    kept.reverse()
    doc = f"{fdef.name} specialized for {', '.join(sorted(zero_args))} = 0 (zero_fold)."
    new = ast.FunctionDef(
        name=name,
        args=fdef.args,
        body=[ast.Expr(ast.Constant(doc)), *kept],
        decorator_list=[],
        returns=None,
        type_params=[],
    )
    module = ast.Module(body=[new], type_ignores=[])
    return ast.unparse(ast.fix_missing_locations(module)) + "\n"


def specialize_zero(
    func: Callable[..., Any], zero_args: Iterable[str], name: str | None = None
) -> Callable[..., Any]:
    """Compile :func:`specialize_source` (globals: ``math`` only, like the generated file)."""
    fname = name or f"{func.__name__}_zero"
    source = specialize_source(func, zero_args, fname)
    namespace: dict[str, Any] = {"math": math}
    exec(compile(source, f"<zero_fold {fname}>", "exec"), namespace)  # noqa: S102
    out = namespace[fname]
    out.__source__ = source
    return out
