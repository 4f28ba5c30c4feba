"""Replayed kernel launches: a plain ``wp.launch`` packs every argument again (tens of
microseconds for the contact kernel's 45 on the launch thread, which bounds a host-driven GPU
step); a replay re-packs only the arguments that changed since the kernel's last launch.

Launches are keyed by a name; :meth:`LaunchCache.clear` forgets them (call it whenever the
arrays behind the names may have been reallocated, e.g. every broad-phase window). An argument
counts as unchanged when it is the same object, or an equal Python number; anything else (a
new array view, a Warp scalar or vector) is packed again, so a replay launches exactly what a
plain launch with the same arguments would.
"""

from __future__ import annotations

import itertools

import warp as wp

_versions = itertools.count(1)  # one counter for every cache: a version number is never handed out twice


def _same(new, old) -> bool:
    return new is old or (type(new) is type(old) and isinstance(new, (int, float)) and new == old)


class LaunchCache:
    def __init__(self, device):
        self.device = device
        self._recorded: dict = {}  # name -> (wp Launch, its arguments, dim)
        self._version: dict = {}  # name -> number, new whenever the launch's kernel, dim or an argument changes
        self._log: list | None = None  # (name, version) of each launch while logging (start_log)

    def clear(self) -> None:
        self._recorded.clear()

    def launch(self, name: str, kernel, dim: int, args: list) -> None:
        entry = self._recorded.get(name)
        if entry is None or entry[0].kernel is not kernel or entry[2] != dim:
            cmd = wp.launch(kernel, dim, args, device=self.device, record_cmd=True)
            self._recorded[name] = (cmd, list(args), dim)
            self._version[name] = next(_versions)
        else:
            cmd, last, _ = entry
            changed = False
            for i, value in enumerate(args):
                if not _same(value, last[i]):
                    cmd.set_param_at_index(i, value)
                    last[i] = value
                    changed = True
            if changed:
                self._version[name] = next(_versions)
        if self._log is not None:
            self._log.append((name, self._version[name]))
        cmd.launch()

    def start_log(self) -> None:
        """Log the launches from now on (:meth:`stop_log`)."""
        self._log = []

    def stop_log(self) -> tuple:
        """((name, version), ...) of the launches since :meth:`start_log`: two equal logs launched the
        same kernels with the same dims and arguments, in the same order."""
        log, self._log = self._log, None
        return tuple(log or ())
