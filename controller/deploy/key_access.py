"""Why the service's user cannot read a file: the user, the owner and the mode, in one line.

The operator key must be readable by the user the controller runs as, and by no one else
(controller.wire.secoc.load_key refuses any right for group or others). The usual mistake
is a key installed root-owned 0600: the open fails with EACCES, which says nothing of whom
to give it to. :func:`unreadable_reason` says it.
"""

from __future__ import annotations

import grp
import os
import pwd
import stat
from pathlib import Path


def _user(uid: int) -> str:
    try:
        return pwd.getpwuid(uid).pw_name
    except KeyError:
        return str(uid)


def _group(gid: int) -> str:
    try:
        return grp.getgrgid(gid).gr_name
    except KeyError:
        return str(gid)


def unreadable_reason(path: str | os.PathLike[str]) -> str | None:
    """One line when this process's user cannot read ``path`` (or reach it through its
    directories) for lack of permission; None when it can, or when the file is absent (a
    missing file is its own error)."""
    target = Path(path)
    uid = os.geteuid()
    me = f"{_user(uid)} (uid {uid})"
    for parent in reversed(target.parents):
        try:
            st = parent.stat()
        except PermissionError:
            continue  # the deepest untraversable directory is reported below
        except OSError:
            return None
        if stat.S_ISDIR(st.st_mode) and not os.access(parent, os.X_OK):
            return (f"{target}: user {me} cannot reach it: directory {parent} is "
                    f"{_user(st.st_uid)}:{_group(st.st_gid)} mode {stat.S_IMODE(st.st_mode):04o}"
                    f" (needs search permission for this user or its group)")
    try:
        st = target.stat()
    except OSError:
        return None
    if os.access(target, os.R_OK):
        return None
    return (f"{target}: user {me} cannot read the operator key file: it is "
            f"{_user(st.st_uid)}:{_group(st.st_gid)} mode {stat.S_IMODE(st.st_mode):04o}; "
            f"chown {_user(uid)} {target} && chmod 0600 {target}")
