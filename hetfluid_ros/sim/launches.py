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

import warp as wp


def _same(new, old) -> bool:
    return new is old or (type(new) is type(old) and isinstance(new, (int, float)) and new == old)


class LaunchCache:
    def __init__(self, device):
        self.device = device
        self._recorded: dict = {}  # name -> (wp Launch, its arguments, dim)

    def clear(self) -> None:
        self._recorded.clear()

    def launch(self, name: str, kernel, dim: int, args: list) -> None:
        entry = self._recorded.get(name)
        if entry is None or entry[0].kernel is not kernel or entry[2] != dim:
            cmd = wp.launch(kernel, dim, args, device=self.device, record_cmd=True)
            self._recorded[name] = (cmd, list(args), dim)
        else:
            cmd, last, _ = entry
            for i, value in enumerate(args):
                if not _same(value, last[i]):
                    cmd.set_param_at_index(i, value)
                    last[i] = value
        cmd.launch()
