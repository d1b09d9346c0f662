"""`hitchview vehicle show CONFIG [--json]`: the vehicle's frames, cameras, IMUs and BEV grid."""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from hitchview.config.vehicle import load_vehicle, vehicle_to_json


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser("vehicle", help="inspect a vehicle configuration")
    actions = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    show = actions.add_parser("show", help="print the vehicle's transforms, cameras, IMUs and BEV grid")
    show.add_argument("config", help="vehicle file: a path or a shipped name (e.g. wheel-loader)")
    show.add_argument("--json", action="store_true", help="one JSON object, matrices row-major")
    show.set_defaults(func=run_show)


def run_show(args: argparse.Namespace) -> int:
    vehicle = load_vehicle(args.config)
    if args.json:
        print(json.dumps(vehicle_to_json(vehicle)))
        return 0
    print(f"vehicle {vehicle.name}")
    print(f"  hitch in tractor      {vehicle.hitch.position_in_tractor_m} m")
    print(f"  trailer in hitch      {vehicle.hitch.trailer_origin_in_hitch_m} m")
    for cam in vehicle.cameras:
        axis = cam.R_body_from_camera @ np.array([0.0, 0.0, 1.0])
        heading_deg = math.degrees(math.atan2(axis[1], axis[0]))
        tilt_down_deg = -math.degrees(math.asin(axis[2]))
        print(
            f"  {cam.id:6s} {cam.body:8s} {cam.model:8s} {cam.width}x{cam.height} "
            f"at {np.round(cam.position_m, 4).tolist()} m, optical axis heading {heading_deg:.1f} deg, "
            f"{tilt_down_deg:.1f} deg below the horizon"
        )
    for imu in vehicle.imus:
        print(f"  imu    {imu.body:8s} source address 0x{imu.source_address:02X}")
    bev = vehicle.bev
    print(
        f"  bev    forward {bev.forward_m} m, left {bev.left_m} m, {bev.m_per_px} m/px "
        f"-> {bev.width}x{bev.height} px"
    )
    return 0
