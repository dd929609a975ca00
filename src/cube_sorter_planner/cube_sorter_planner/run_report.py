"""What a sorting run did, for run_report.json and the timeline plot (no rclpy).

The coordinator feeds a ``RunRecorder`` as it goes: state transitions, phase durations (sim and
wall seconds), cube outcomes; ``write(dir)`` writes ``run_report.json`` atomically and
``timeline.png``. Images (before/after) are written from sensor_msgs/Image messages.
"""
from __future__ import annotations

import json
import os
import threading
from collections import defaultdict
from pathlib import Path

from cube_sorter_robot.files import write_text_atomic

PHASES = ("perceive", "plan", "move", "grip")


def _pyplot():
    """matplotlib.pyplot on the Agg backend (no display), imported on first use."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


class RunRecorder:
    def __init__(self, scene_name: str):
        self.scene_name = scene_name
        self.timeline: list[dict] = []          # {"state", "sim_s", "wall_s", "why"}
        self.segments: list[dict] = []          # {"phase", "label", "sim_s", "wall_s", "end_sim_s"}
        self.totals = defaultdict(lambda: [0.0, 0.0])
        self.per_cube: list[dict] = []
        self.cubes = []
        self.assignment: dict[int, int] = {}
        self.retries = 0
        self.sorted_seen = 0
        self.photos: list[dict] = []            # {"stamp_ns", "where", "sim_s"}: each photo a plan used
        self.final_state = ""
        self.start = None
        self.end = None

    def transition(self, state: str, sim_s: float, wall_s: float, why: str) -> None:
        if self.start is None:
            self.start = (sim_s, wall_s)
        self.timeline.append({"state": state, "sim_s": sim_s, "wall_s": wall_s, "why": why})

    def add_phase(self, phase: str, sim_s: float, wall_s: float, label: str = "") -> None:
        self.totals[phase][0] += sim_s
        self.totals[phase][1] += wall_s
        self.segments.append({"phase": phase, "label": label or phase, "sim_s": sim_s, "wall_s": wall_s})

    def photo(self, stamp_ns: int, where: str, sim_s: float) -> None:
        """A photo a plan was made from: its frame's stamp and where the arm was (``"photo pose"``,
        ``"in place"``, ``"joint 1 turned +20 deg"``, ``"joint 1 turned +20 deg, while turning"``:
        the frame taken before the turn ended)."""
        self.photos.append({"stamp_ns": int(stamp_ns), "where": where, "sim_s": sim_s})

    def cube_done(self, rec, sim_s: float, wall_s: float) -> None:
        self.per_cube.append({"marker_id": rec.marker_id, "box": rec.box, "attempts": rec.attempts,
                              "sim_s": sim_s, "wall_s": wall_s})
        if len(self.per_cube) == 1:   # the plot's library loads while the arm works, not after DONE (0.5 s)
            threading.Thread(target=_pyplot, name="load-pyplot", daemon=True).start()

    def finished(self, state: str, sim_s: float, wall_s: float) -> None:
        self.final_state = state
        self.end = (sim_s, wall_s)

    def save_image(self, name: str, msg, report_dir: str) -> str | None:
        if not report_dir or msg is None:
            return None
        import cv2

        from cube_sorter_vision.image_files import write_image_atomic
        from cube_sorter_vision.ros_image import msg_to_image

        try:
            img = msg_to_image(msg)
        except ValueError:
            return None
        if msg.encoding == "rgb8":
            img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
        try:
            return str(write_image_atomic(Path(report_dir) / f"{name}.png", img))
        except OSError:       # the report's images are a courtesy: the run goes on without them
            return None

    def counts(self) -> dict:
        out = defaultdict(int)
        for c in self.cubes:
            out[c.outcome_name] += 1
        return dict(out)

    def durations(self) -> tuple[float, float]:
        if self.start is None or self.end is None:
            return 0.0, 0.0
        return self.end[0] - self.start[0], self.end[1] - self.start[1]

    def summary_line(self) -> str:
        c = self.counts()
        sim, wall = self.durations()
        return (f"{self.final_state}: {c.get('sorted', 0)} sorted, {c.get('skipped', 0) + c.get('failed', 0)} "
                f"skipped of {len(self.cubes)} cubes seen; {sim:.1f} s simulated, {wall:.1f} s wall")

    def report(self) -> dict:
        sim, wall = self.durations()
        n_sorted = sum(c.outcome_name == "sorted" for c in self.cubes)
        return {
            "scene": self.scene_name,
            "final_state": self.final_state,
            "summary": self.summary_line(),
            "assignment": {str(k): v for k, v in sorted(self.assignment.items())},
            "counts": {"cubes_seen": len(self.cubes), "sorted": n_sorted, **self.counts(),
                       "grasp_retries": self.retries,
                       "blocked": sum(c.blocks for c in self.cubes),
                       "parked": sum(c.parks for c in self.cubes),
                       "pushed": sum(c.pushes for c in self.cubes),
                       "photos": len(self.photos),
                       "photos_at_photo_pose": sum(p["where"] == "photo pose" for p in self.photos),
                       "photos_in_place": sum(p["where"] == "in place" for p in self.photos),
                       "photos_while_turning": sum(p["where"].endswith("while turning") for p in self.photos)},
            "cubes": [{"marker_id": c.marker_id, "first_seen_xy": list(c.first_xy_m), "outcome": c.outcome_name,
                       "reason": c.reason_text, "reason_kind": c.reason.name.lower(), "box": c.box,
                       "attempts": c.attempts, "blocks": c.blocks, "parks": c.parks,
                       "pushes": c.pushes, "push": c.push, "grasp": c.grasp}
                      for c in self.cubes],
            "timings": {
                "total_sim_s": sim, "total_wall_s": wall,
                "real_time_factor": sim / wall if wall > 0 else None,
                "cubes_per_sim_minute": 60.0 * n_sorted / sim if sim > 0 else None,
                "phases": {k: {"sim_s": v[0], "wall_s": v[1]} for k, v in self.totals.items()},
                "per_cube": self.per_cube,
            },
            "timeline": self.timeline,
            "photos": self.photos,
        }

    def write(self, report_dir: str) -> Path:
        d = Path(report_dir)
        path = write_text_atomic(d / "run_report.json", json.dumps(self.report(), indent=2) + "\n")
        self.plot_timeline(d / "timeline.png")
        return path

    def plot_timeline(self, path: Path) -> None:
        plt = _pyplot()
        if not self.timeline:
            return
        t0 = self.timeline[0]["sim_s"]
        states = ["INIT", "PHOTO", "BOXES", "LAYER", "ORDER", "SORT_CUBE", "DONE", "ERROR"]
        colours = dict(zip(states, ["#999999", "#1f77b4", "#9467bd", "#8c564b", "#e377c2", "#2ca02c",
                                    "#17becf", "#d62728"]))
        fig, (ax, ax2) = plt.subplots(2, 1, figsize=(11, 4.5), gridspec_kw={"height_ratios": [1, 2]})
        for a, b in zip(self.timeline, self.timeline[1:] + [None]):
            start = a["sim_s"] - t0
            end = (b["sim_s"] if b else (self.end or (a["sim_s"], 0))[0]) - t0
            ax.barh(0, max(end - start, 1e-3), left=start, color=colours.get(a["state"], "k"))
        ax.set_yticks([])
        ax.set_xlabel("simulated time [s]")
        ax.legend(handles=[plt.Rectangle((0, 0), 1, 1, color=colours[s]) for s in states], labels=states,
                  ncol=8, fontsize=7, loc="lower center", bbox_to_anchor=(0.5, 1.02))
        fig.suptitle(f"{self.scene_name}: {self.summary_line()}", fontsize=9)
        ids = [c["marker_id"] for c in self.per_cube]
        ax2.bar(range(len(self.per_cube)), [c["sim_s"] for c in self.per_cube], color="#2ca02c")
        ax2.set_xticks(range(len(ids)), [str(i) for i in ids], fontsize=7)
        ax2.set_xlabel("cube (marker id), in the order sorted")
        ax2.set_ylabel("sim s per cube")
        fig.tight_layout()
        tmp = path.with_name(".timeline.tmp.png")
        fig.savefig(tmp, dpi=100)
        plt.close(fig)
        os.replace(tmp, path)
