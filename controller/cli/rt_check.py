"""placeholder"""

from __future__ import annotations


def add_subparser(sub, name: str) -> None:
    p = sub.add_parser(name, help="real-time check")
    p.set_defaults(func=lambda a: 0)
