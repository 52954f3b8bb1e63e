"""``python -m dsq.ship_weights``: copy trained models into the package, with their model card.

Copies ``data/models/{seg,fit,complete}.pt`` (as ``dvc repro`` trained them) to ``dsq/weights/``
and writes ``dsq/weights/MODEL_CARD.md`` from what the files themselves hold (their config and
test metrics), the out-of-distribution tables of stage ``evaluate`` (``reports/eval/metrics.json``,
where it is there), the params profile and the git commit they were trained at. These are the
weights ``python -m dsq recognise`` / ``grasp`` fall back to when there is no ``data/models``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

from dsq.config import load_params
from dsq.errors import DsqError
from dsq.nets.model_file import load_payload

#: The weights folder inside the package.
WEIGHTS = Path(__file__).resolve().parent / "weights"
#: Most the shipped weights may weigh together.
MAX_BYTES = 20 * 1024 * 1024


def _commit() -> str:
    run = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    return run.stdout.strip() if run.returncode == 0 else "unknown"


def _ood_rows(ev: dict) -> str:
    """Markdown rows of the out-of-distribution tables: each method's comparison with the best
    naive completion (``reports/eval/metrics.json``)."""
    rows = []
    for table, title in (("free_pose", "free pose"), ("tabletop", "on a table")):
        for key in ("vs_best_naive", "completion_vs_best_naive"):
            c = ev.get(table, {}).get(key)
            if c:
                low, high = c["ci95"]
                rows.append(f"| {title} | {c['method']} | {c['iou']:.3f} | {c['best_naive']} {c['best_naive_iou']:.3f} "
                            f"| {c['difference']:+.3f} [{low:+.3f}, {high:+.3f}] | {c.get('of_ceiling', float('nan')):.2f} |")
    return "\n".join(rows)


def completion_card(complete: dict, ev: dict | None) -> str:
    """The model card's section on the completion network (``complete.pt``)."""
    cm, cc = complete["metrics"], complete["config"]
    ood = ("" if not ev else "\n\nOut-of-distribution tables of stage `evaluate` (meshes no one here made, never in "
           "training; docs/evaluation.md), each method against the best naive completion, paired 95 % bootstrap "
           "interval over meshes:\n\n| table | method | mean IoU | best naive | difference [95 %] | of ceiling |\n"
           "| --- | --- | --- | --- | --- | --- |\n" + _ood_rows(ev))
    return f"""

## Completion network (`complete.pt`)

- **Data.** Views of pybullet_data's `random_urdfs` 100–999 and of stage `synth`'s train-split objects
  ({cm['meshes']['train']} meshes train, {cm['meshes']['val']} validate; {cm['views']['train']} / {cm['views']['val']}
  views), free pose and on the table (docs/completion.md). `random_urdfs` 000–099 and the household
  meshes are evaluation's and never enter training.
- **Network.** {cc['input_points']} points and their table shadows, encoder {cc['point_width']} / code {cc['code']},
  decoder {cc['blocks']} blocks of {cc['width']} reading each query's distances to its
  {cc.get('local_k', 0)} nearest visible points; trained {cm['train_seconds']:.0f} s (data {cm['data_seconds']:.0f} s).
- **Validation** (held-out meshes): occupancy IoU at the queries **{cm['val_iou']:.3f}**, accuracy
  {cm['val_accuracy']:.3f}.{ood}
"""


def model_card(seg: dict, fit: dict, params: dict, commit: str, sizes: dict[str, int]) -> str:
    """The Markdown model card of a segmentation and a fitting payload."""
    sm, fm = seg["metrics"], fit["metrics"]
    per = fm.get("test_per_primitive", {})
    rows = "\n".join(f"| {c.replace('_', ' ')} | {v['iou_mesh'] if v['iou_mesh'] is None else round(v['iou_mesh'], 3)} "
                     f"| {v['count']} |" for c, v in per.items())
    return f"""# Shipped weights: model card

`seg.pt` (DGCNN part segmentation) and `fit.pt` (SDSFN), the weights `python -m dsq recognise` and
`grasp` use when neither `--models` nor a trained `data/models/` is there, and `complete.pt`, the
class-agnostic completion network (below).

- **Data.** The procedural objects of stage `synth` (six primitive families and six composites,
  {params['synth']['objects_per_class']} objects per class, split by object instance), rendered from
  {params['render']['views']} views with the depth-noise model of docs/rendering.md; no real scans.
- **Profile.** `{params.get('profile', '?')}` (seed {params['seed']}); segmentation
  {seg['config']['input_points']} points, widths {seg['config']['widths']}; fitting
  {fit['config']['input_points']} points, widths {fit['config']['widths']}, networks
  `{fit['config']['networks']}`.
- **Shipped** at commit `{commit}`; trained by `dvc repro train_seg train_fit` on {sm.get('device', '?')}:
  segmentation {sm.get('train_seconds', 0):.0f} s, fitting {fm.get('train_seconds', 0):.0f} s.
- **Files.** seg.pt {sizes['seg.pt'] / 1e6:.2f} MB, fit.pt {sizes['fit.pt'] / 1e6:.2f} MB, complete.pt
  {sizes['complete.pt'] / 1e6:.2f} MB; tensors and
  plain values only, read with `torch.load(weights_only=True)`.

## Test metrics (test split, never seen in training)

- Segmentation accuracy (Hungarian-matched): **{sm['test_accuracy']:.3f}** ({sm['samples']['test']} samples).
- Fitting, mean voxel IoU against the mesh over the primitive families:
  **{fm['test_iou_mesh_mean_over_primitives']:.3f}** ({fm['samples']['test']} samples).

| primitive | IoU vs mesh | samples |
| --- | --- | --- |
{rows}

Limits: trained on synthetic shapes only; the figures above are on held-out synthetic objects.
"""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dsq.ship_weights", description=__doc__.splitlines()[0])
    parser.add_argument("--models", type=Path, default=Path("data/models"))
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    parser.add_argument("--eval", type=Path, default=Path("reports/eval/metrics.json"))
    args = parser.parse_args(argv)
    try:
        seg = load_payload(args.models / "seg.pt", "segmentation")
        fit = load_payload(args.models / "fit.pt", "fitting")
        complete = load_payload(args.models / "complete.pt", "completion")
        params = load_params(args.params)
        ev = json.loads(args.eval.read_text()) if args.eval.is_file() else None
    except (DsqError, FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    sizes = {name: (args.models / name).stat().st_size for name in ("seg.pt", "fit.pt", "complete.pt")}
    if sum(sizes.values()) > MAX_BYTES:
        print(f"error: {args.models}: {sum(sizes.values()) / 1e6:.1f} MB of weights, over the 20 MB to ship",
              file=sys.stderr)
        return 2
    WEIGHTS.mkdir(exist_ok=True)
    for name in sizes:
        shutil.copyfile(args.models / name, WEIGHTS / name)
    card = model_card(seg, fit, params, _commit(), sizes).rstrip("\n") + completion_card(complete, ev)
    (WEIGHTS / "MODEL_CARD.md").write_text(card)
    print(f"shipped {', '.join(sizes)} ({sum(sizes.values()) / 1e6:.2f} MB) and MODEL_CARD.md to {WEIGHTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
