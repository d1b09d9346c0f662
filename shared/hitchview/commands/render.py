"""`hitchview render`: one BEV from camera image files and two IMU orientations (offline)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2

from hitchview.adapters.images import decode_image
from hitchview.bev.poses import PLANE_MODES
from hitchview.bev.renderer import BevRenderer, BevSettings
from hitchview.config.vehicle import load_vehicle
from hitchview.core.poses import BodyPoses
from hitchview.core.vocabulary import BODIES, DECODE_SCALES
from hitchview.errors import HitchviewError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "render",
        help="render one BEV image from camera images and IMU orientations",
        description=(
            "Writes BEV.png and, beside it, BEV.json with the grid's frame, T_pix_from_bev and each "
            "camera's status. Images: JPEG or PNG, at the camera's size or 1/2, 1/4, 1/8 of it."
        ),
    )
    parser.add_argument("config", help="vehicle file: a path or a shipped name (e.g. wheel-loader)")
    parser.add_argument(
        "--image", action="append", default=[], metavar="ID=PATH", help="a camera image (repeat; any subset)"
    )
    for body in BODIES:
        parser.add_argument(
            f"--{body}-rpy",
            nargs=3,
            type=float,
            required=True,
            metavar=("R", "P", "Y"),
            help=f"{body} world roll pitch yaw, degrees, FLU, as its IMU reports",
        )
    parser.add_argument("--plane", choices=PLANE_MODES, default="tilted", help="ground plane model")
    parser.add_argument("--no-gain", action="store_true", help="switch photometric gain compensation off")
    parser.add_argument("--no-vehicle", action="store_true", help="do not draw the vehicle outlines")
    parser.add_argument("--out", required=True, help="output image (.png or .jpg)")
    parser.set_defaults(func=run)


def parse_images(specs: list[str], known_ids: tuple[str, ...]) -> dict[str, Path]:
    """{camera id: path} from ID=PATH arguments; unknown ids and unreadable files are errors."""
    images: dict[str, Path] = {}
    for spec in specs:
        cam_id, sep, path = spec.partition("=")
        if not sep or not cam_id or not path:
            raise HitchviewError(f"--image {spec!r}: expected ID=PATH, e.g. cam1=front.png")
        if cam_id not in known_ids:
            raise HitchviewError(
                f"--image {spec!r}: unknown camera id {cam_id!r}, expected one of {known_ids}"
            )
        if cam_id in images:
            raise HitchviewError(f"--image {spec!r}: camera {cam_id} given twice")
        images[cam_id] = Path(path)
    return images


def run(args: argparse.Namespace) -> int:
    vehicle = load_vehicle(args.config)
    renderer = BevRenderer(
        vehicle,
        BevSettings(
            plane_mode=args.plane, gain_compensation=not args.no_gain, draw_vehicle=not args.no_vehicle
        ),
    )
    frames = {}
    for cam_id, path in parse_images(args.image, renderer.camera_ids).items():
        try:
            image = decode_image(path.read_bytes())
        except OSError as exc:
            raise HitchviewError(f"--image {cam_id}={path}: cannot read the file ({exc.strerror})") from None
        except ValueError:
            raise HitchviewError(
                f"--image {cam_id}={path}: not an image file (expected JPEG or PNG)"
            ) from None
        status, _ = renderer.camera_status({cam_id: image})
        if status[cam_id] != "present":
            cam = vehicle.camera(cam_id)
            sizes = ", ".join(f"{-(-cam.width // s)}x{-(-cam.height // s)}" for s in DECODE_SCALES)
            raise HitchviewError(
                f"--image {cam_id}={path}: image is {image.shape[1]}x{image.shape[0]}, expected "
                f"{cam.width}x{cam.height} as in {args.config} or 1/2, 1/4, 1/8 of it ({sizes})"
            )
        frames[cam_id] = image
    poses = BodyPoses.from_imu_rpy_deg(vehicle, tuple(args.tractor_rpy), tuple(args.trailer_rpy))
    with renderer:
        frame = renderer.render(frames, poses)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), frame.image):
        raise HitchviewError(f"--out {out}: cannot write the image (expected a .png or .jpg path)")
    meta = {
        "frame": "bev",
        "m_per_px": vehicle.bev.m_per_px,
        "width": vehicle.bev.width,
        "height": vehicle.bev.height,
        "T_pix_from_bev": frame.T_pix_from_bev.tolist(),
        "plane": args.plane,
        "cameras": sorted(frames),
        "missing": list(frame.missing),
        "status": frame.status,
        "scales": frame.scales,
    }
    out.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")
    print(f"wrote {out} and {out.with_suffix('.json')} ({len(frames)} cameras, plane {args.plane})")
    return 0
