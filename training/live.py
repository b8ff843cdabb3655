"""TensorBoard while a run goes on (``--tensorboard``): its rows as event files, written after every chunk.

The tags and steps are those of ``python -m training.export tensorboard`` (:func:`training.export.write_tensorboard`),
one TensorBoard run per run (``tensorboard/<algo>-seed<k>/``): a live run's events and an export of its
``metrics.jsonl`` afterwards read back the same. A resumed run first writes its folder's event files anew from the
rows it keeps (those up to its checkpoint), as an export would, so the points the stopped command logged after its
checkpoint are gone; a TensorBoard that was watching still shows them until it is restarted.
"""

from __future__ import annotations

from pathlib import Path

from training.export import summary_writer, tensorboard_scalars, write_tensorboard


class LiveTensorBoard:
    """Event files of one run folder, written as the training loop appends rows (``Program(live_log=...)``)."""

    def __init__(self, run_dir: Path):
        self.SummaryWriter = summary_writer()  # refused now, with the pip command, rather than after a chunk
        self.out = Path(run_dir) / "tensorboard"
        self.writers: dict[tuple[str, int], object] = {}
        if any(line.strip() for line in (Path(run_dir) / "metrics.jsonl").read_text().splitlines()):
            write_tensorboard(run_dir)  # a resumed run: the rows it continues from, and none after them

    def write(self, rows: list[dict]) -> None:
        """Log ``rows`` (as metrics.jsonl holds them) and flush, so TensorBoard shows them now."""
        touched = set()
        for row in rows:
            run = (row["algo"], row["seed"])
            if run not in self.writers:
                self.writers[run] = self.SummaryWriter(str(self.out / f"{run[0]}-seed{run[1]}"))
            for tag, value, step in tensorboard_scalars(row):
                self.writers[run].add_scalar(tag, value, step)
            touched.add(run)
        for run in touched:
            self.writers[run].flush()

    def close(self) -> None:
        for writer in self.writers.values():
            writer.close()
        self.writers = {}
