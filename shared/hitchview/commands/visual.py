"""`hitchview visual estimate CONFIG --image ID=PATH ... [--json]`: one articulation estimate from images."""

from __future__ import annotations

import argparse
import json
from typing import cast

from hitchview.adapters.images import decode_image
from hitchview.commands.render import parse_images
from hitchview.config.vehicle import load_vehicle
from hitchview.errors import HitchviewError
from hitchview.visual.estimator import VisualEstimator, VisualEstimatorSettings
from hitchview.visual.features import FEATURE_KINDS
from hitchview.visual.pairs import METHODS


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser("visual", help="the visual articulation estimator")
    actions = parser.add_subparsers(dest="visual", metavar="ACTION", required=True)
    estimate = actions.add_parser(
        "estimate",
        help="estimate the articulation from one set of side-camera images",
        description=(
            "Relative trailer-in-tractor angles (FLU, ZYX) from the vehicle file's visual_pairs. "
            "Images: JPEG or PNG, at the camera's size or 1/2, 1/4, 1/8 of it."
        ),
    )
    estimate.add_argument("config", help="vehicle file: a path or a shipped name (e.g. wheel-loader)")
    estimate.add_argument(
        "--image", action="append", default=[], metavar="ID=PATH", help="a camera image (repeat)"
    )
    estimate.add_argument("--method", choices=METHODS, default=VisualEstimatorSettings().method)
    estimate.add_argument("--features", choices=FEATURE_KINDS, default=VisualEstimatorSettings().features)
    estimate.add_argument("--json", action="store_true", help="print one JSON object")
    estimate.set_defaults(func=run_estimate)


def run_estimate(args: argparse.Namespace) -> int:
    vehicle = load_vehicle(args.config)
    estimator = VisualEstimator(vehicle, VisualEstimatorSettings(method=args.method, features=args.features))
    images = {}
    for cam_id, path in parse_images(args.image, tuple(cam.id for cam in vehicle.cameras)).items():
        try:
            # Decoded at the estimator's scale: a finer image would alias in its top-down grid.
            scale = estimator.decode_scale(cam_id) if cam_id in estimator.camera_ids else 1
            images[cam_id] = decode_image(path.read_bytes(), scale, grey=True)
        except OSError as exc:
            raise HitchviewError(f"--image {cam_id}={path}: cannot read the file ({exc.strerror})") from None
        except ValueError as exc:
            raise HitchviewError(f"--image {cam_id}={path}: {exc}") from None
    missing = [cam for cam in estimator.camera_ids if cam not in images]
    if len(missing) == len(estimator.camera_ids):
        raise HitchviewError(
            f"--image: expected images of the paired cameras {', '.join(estimator.camera_ids)}"
        )
    summary = estimator.estimate(images, stamp_ns=0).summary()
    if args.json:
        print(json.dumps(summary))
    else:
        yaw = summary["yaw_deg"]
        state = "confident" if summary["confident"] else "not confident"
        print(f"articulation yaw {yaw} deg ({state}, confidence {summary['confidence']})")
        pairs = cast(dict[str, dict[str, object]], summary["pairs"])
        for name, pair in pairs.items():
            reason = f" ({pair['reason']})" if "reason" in pair else ""
            print(
                f"  {name}: yaw {pair['yaw_deg']} deg, {pair['inliers']}/{pair['matches']} inliers, "
                f"used {pair['used']}{reason}"
            )
    return 0
