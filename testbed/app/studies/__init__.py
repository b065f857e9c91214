"""The studies beyond the thesis' tables: ``testbed study ...`` and ``testbed stress``."""

from __future__ import annotations

import re

_ROLE = re.compile(r":(?:mod|data|func|class|meth|attr):`(~?)([^`]+)`")


def as_markdown(doc: str) -> str:
    """A docstring's reST cross-references as markdown code spans, for the reports that open with
    their study's docstring: ``:data:`SEEDS``` -> `` `SEEDS` ``, ``:func:`~a.b.c``` -> `` `c` ``."""
    return _ROLE.sub(lambda m: f"`{m.group(2).rsplit('.', 1)[-1] if m.group(1) else m.group(2)}`", doc)
