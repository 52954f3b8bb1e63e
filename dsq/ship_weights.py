"""``python -m dsq.ship_weights``: copy trained models into the package, with their model card.

Copies ``data/models/{seg,fit}.pt`` (as ``dvc repro`` trained them) to ``dsq/weights/`` and
writes ``dsq/weights/MODEL_CARD.md`` from what the files themselves hold (their config and
test metrics), the params profile and the git commit they were trained at. These are the
weights ``python -m dsq recognise`` / ``grasp`` fall back to when there is no ``data/models``.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

from dsq.config import load_params
from dsq.nets.model_file import load_payload

#: The weights folder inside the package.
WEIGHTS = Path(__file__).resolve().parent / "weights"
#: Most the shipped weights may weigh together.
MAX_BYTES = 20 * 1024 * 1024


def _commit() -> str:
    run = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    return run.stdout.strip() if run.returncode == 0 else "unknown"


def model_card(seg: dict, fit: dict, params: dict, commit: str, sizes: dict[str, int]) -> str:
    """The Markdown model card of a segmentation and a fitting payload."""
    sm, fm = seg["metrics"], fit["metrics"]
    per = fm.get("test_per_primitive", {})
    rows = "\n".join(f"| {c.replace('_', ' ')} | {v['iou_mesh'] if v['iou_mesh'] is None else round(v['iou_mesh'], 3)} "
                     f"| {v['count']} |" for c, v in per.items())
    return f"""# Shipped weights: model card

`seg.pt` (DGCNN part segmentation) and `fit.pt` (SDSFN), the weights `python -m dsq recognise` and
`grasp` use when neither `--models` nor a trained `data/models/` is there.

- **Data.** The procedural objects of stage `synth` (six primitive families and six composites,
  {params['synth']['objects_per_class']} objects per class, split by object instance), rendered from
  {params['render']['views']} views with the depth-noise model of docs/rendering.md; no real scans.
- **Profile.** `{params.get('profile', '?')}` (seed {params['seed']}); segmentation
  {seg['config']['input_points']} points, widths {seg['config']['widths']}; fitting
  {fit['config']['input_points']} points, widths {fit['config']['widths']}, networks
  `{fit['config']['networks']}`.
- **Trained** at commit `{commit}` by `dvc repro train_seg train_fit`, on {sm.get('device', '?')}:
  segmentation {sm.get('train_seconds', 0):.0f} s, fitting {fm.get('train_seconds', 0):.0f} s.
- **Files.** seg.pt {sizes['seg.pt'] / 1e6:.2f} MB, fit.pt {sizes['fit.pt'] / 1e6:.2f} MB; tensors and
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
    args = parser.parse_args(argv)
    try:
        seg = load_payload(args.models / "seg.pt", "segmentation")
        fit = load_payload(args.models / "fit.pt", "fitting")
        params = load_params(args.params)
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    sizes = {name: (args.models / name).stat().st_size for name in ("seg.pt", "fit.pt")}
    if sum(sizes.values()) > MAX_BYTES:
        print(f"error: {args.models}: {sum(sizes.values()) / 1e6:.1f} MB of weights, over the 20 MB to ship",
              file=sys.stderr)
        return 2
    WEIGHTS.mkdir(exist_ok=True)
    for name in sizes:
        shutil.copyfile(args.models / name, WEIGHTS / name)
    (WEIGHTS / "MODEL_CARD.md").write_text(model_card(seg, fit, params, _commit(), sizes))
    print(f"shipped {', '.join(sizes)} ({sum(sizes.values()) / 1e6:.2f} MB) and MODEL_CARD.md to {WEIGHTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
