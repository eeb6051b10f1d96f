"""The live progress line of `rearrange run` (simulated and on hardware)."""

from __future__ import annotations

import time


class ProgressLine:
    """The live line on a terminal (redrawn at most 4 times a second), or a line per push elsewhere."""

    def __init__(self, stream, *, enabled: bool):
        self.stream = stream
        self.enabled = enabled
        self.tty = stream.isatty()
        self.last = 0.0
        self.pushes = -1

    def __call__(self, st, sim_s: float, wall_s: float) -> None:
        if not self.enabled:
            return
        line = (f"sim {sim_s:7.1f} s | {st.mode:<9} | pushes {st.pushes_sent} ({st.pushes_aborted} aborted) | "
                f"at goal {st.objects_at_goal}/{st.num_objects} | replans {st.replans} | "
                f"{sim_s / max(wall_s, 1e-9):.2f}x real time")
        if self.tty:
            now = time.perf_counter()
            if now - self.last >= 0.25 or st.finished:
                self.last = now
                print("\r" + line, end="", file=self.stream, flush=True)
        elif st.pushes_sent != self.pushes or st.finished:
            self.pushes = st.pushes_sent
            print(line, file=self.stream, flush=True)

    def close(self) -> None:
        if self.enabled and self.tty:
            print(file=self.stream, flush=True)


__all__ = ["ProgressLine"]
