"""Safe parsing of the expressions of a system file into sympy: nothing of the file is executed.

The text is parsed by Python's `ast` (a parser only: no evaluation) and the tree is walked against
a whitelist: numbers, the declared names, + - * / ** and unary minus, and calls of the functions in
FUNCTIONS with positional arguments.  Everything else (attribute access, subscripts, lambdas,
comprehensions, strings, keywords, names not declared, dunder names) is rejected with a message
naming the offending piece.  The sympy expression is built node by node from the checked tree;
sympy's own parser (sympify/parse_expr, which call eval) is never used.
"""
from __future__ import annotations

import ast
import keyword
import math
import re
from typing import Mapping

import sympy as sp

#: Functions a system file may call (name in the file -> sympy function).  Smooth ones only: the
#: derivation differentiates every expression (abs, sign, min/max would give non-smooth models).
FUNCTIONS = {"sin": sp.sin, "cos": sp.cos, "tan": sp.tan, "asin": sp.asin, "acos": sp.acos, "atan": sp.atan,
             "atan2": sp.atan2, "sinh": sp.sinh, "cosh": sp.cosh, "tanh": sp.tanh, "exp": sp.exp, "log": sp.log,
             "sqrt": sp.sqrt}
#: Constants every expression may use.
CONSTANTS = {"pi": sp.pi}
#: Longest expression text accepted, deepest tree, largest numeric exponent (x**1000 or 10**10**10
#: would make sympy expand huge numbers or polynomials).
MAX_LENGTH = 5000
MAX_DEPTH = 60
MAX_EXPONENT = 64

NAME_PATTERN = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
RESERVED = set(FUNCTIONS) | set(CONSTANTS) | {"t"}


class ExpressionError(ValueError):
    """An expression that is malformed or uses something outside the whitelist (message says what)."""


def check_name(name) -> str | None:
    """None if `name` may name a coordinate, parameter or input; otherwise why it may not."""
    if not isinstance(name, str) or not NAME_PATTERN.match(name):
        return f"{name!r} is not a name (letters, digits and _, starting with a letter)"
    if keyword.iskeyword(name) or name in RESERVED:
        return f"{name!r} is reserved (a Python keyword, a function, a constant or t)"
    if name.endswith("_dot"):
        return f"{name!r} ends in _dot, which names velocities"
    return None


_BINARY = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b, ast.Mult: lambda a, b: a * b,
           ast.Div: lambda a, b: a / b}


def parse_expression(text, symbols: Mapping[str, sp.Symbol]) -> sp.Expr:
    """The sympy expression of `text` (a string or a number) over `symbols` {name: Symbol}.

    Raises ExpressionError saying what is wrong (syntax, an unknown name, a forbidden construct)."""
    if isinstance(text, bool):
        raise ExpressionError(f"{text!r} is not an expression")
    if isinstance(text, (int, float)):
        text = repr(text)
    if not isinstance(text, str):
        raise ExpressionError(f"expected an expression (a string or a number), got {type(text).__name__} {text!r}")
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"expression is longer than {MAX_LENGTH} characters")
    if not text.strip():
        raise ExpressionError("empty expression")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(f"malformed expression {text!r}: {exc.msg} at column {exc.offset}") from None
    return _Builder(symbols, text).build(tree.body, 0)


class _Builder:
    def __init__(self, symbols: Mapping[str, sp.Symbol], text: str):
        self.symbols = symbols
        self.text = text

    def fail(self, what: str):
        raise ExpressionError(f"{what} in {self.text!r}")

    def build(self, node: ast.AST, depth: int) -> sp.Expr:
        if depth > MAX_DEPTH:
            self.fail(f"expression nested deeper than {MAX_DEPTH}")
        if isinstance(node, ast.Constant):
            value = node.value
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                self.fail(f"{value!r} is not a number")
            if isinstance(value, float) and not math.isfinite(value):
                self.fail(f"number {value!r} is not finite")
            # a decimal literal as the exact rational of its shortest repr: printed back as p/q, it
            # evaluates to the same double, and it simplifies exactly (0.5 x + 0.5 x = x)
            return sp.Integer(value) if isinstance(value, int) else sp.Rational(repr(value))
        if isinstance(node, ast.Name):
            name = node.id
            if name.startswith("__"):
                self.fail(f"name {name!r} is not allowed")
            if name in self.symbols:
                return self.symbols[name]
            if name in CONSTANTS:
                return CONSTANTS[name]
            if name in FUNCTIONS:
                self.fail(f"function {name!r} used without arguments")
            known = ", ".join(sorted(self.symbols))
            self.fail(f"unknown symbol {name!r} (known: {known}; functions: {', '.join(FUNCTIONS)}; pi)")
        if isinstance(node, ast.BinOp):
            if isinstance(node.op, ast.BitXor):
                self.fail("'^' is not a power: write '**'")
            left, right = self.build(node.left, depth + 1), self.build(node.right, depth + 1)
            if isinstance(node.op, ast.Pow):
                if right.is_Number and abs(float(right)) > MAX_EXPONENT:
                    self.fail(f"exponent {right} larger than {MAX_EXPONENT}")
                return left ** right
            op = _BINARY.get(type(node.op))
            if op is None:
                self.fail(f"operator {type(node.op).__name__} is not allowed (use + - * / **)")
            return op(left, right)
        if isinstance(node, ast.UnaryOp):
            operand = self.build(node.operand, depth + 1)
            if isinstance(node.op, ast.USub):
                return -operand
            if isinstance(node.op, ast.UAdd):
                return operand
            self.fail(f"operator {type(node.op).__name__} is not allowed")
        if isinstance(node, ast.Call):
            if isinstance(node.func, ast.Attribute):
                self.fail("attribute access ('.') is not allowed")
            if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
                what = node.func.id if isinstance(node.func, ast.Name) else ast.dump(node.func)[:60]
                self.fail(f"call of {what!r} is not allowed (functions: {', '.join(FUNCTIONS)})")
            if node.keywords or any(isinstance(a, ast.Starred) for a in node.args):
                self.fail(f"{node.func.id}() takes positional arguments only")
            arity = 2 if node.func.id == "atan2" else 1
            if len(node.args) != arity:
                self.fail(f"{node.func.id}() takes {arity} argument(s), got {len(node.args)}")
            return FUNCTIONS[node.func.id](*(self.build(a, depth + 1) for a in node.args))
        if isinstance(node, ast.Attribute):
            self.fail("attribute access ('.') is not allowed")
        if isinstance(node, ast.Compare):
            self.fail("a comparison is not an expression (write an equation as 'lhs = rhs' only in constraints)")
        self.fail(f"{type(node).__name__} is not allowed")
        raise AssertionError  # pragma: no cover


def parse_equation(text, symbols: Mapping[str, sp.Symbol]) -> sp.Expr:
    """'lhs = rhs' (or an expression meaning '= 0') as the expression lhs - rhs."""
    if isinstance(text, str) and text.count("=") == 1 and "==" not in text:
        lhs, rhs = text.split("=")
        return parse_expression(lhs, symbols) - parse_expression(rhs, symbols)
    if isinstance(text, str) and "=" in text:
        raise ExpressionError(f"an equation has exactly one '=': {text!r}")
    return parse_expression(text, symbols)
