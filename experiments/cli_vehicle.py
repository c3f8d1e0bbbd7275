"""The vehicle on the command line: ``replan vehicle show [FILE]``, the ``--vehicle FILE``
option of the other commands, and the rule that picks a mission's error profile.

A vehicle is a TOML file (:mod:`replan.vehicle_file`) or the name of a shipped one
(:data:`replan.vehicle_file.SHIPPED_VEHICLES`: ``tri-ton``, the default). The error profile a
command runs in is, in this order: an explicit ``--profile``, the vehicle file's ``[errors]``
profile, the command's default (:func:`resolve_profile`).

:mod:`replan.vehicle_file` is imported only when a vehicle is read, as ``replan``'s commands
import what they use (building the parser stays quick).
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from replan.errors import ErrorProfile
    from replan.vehicle_file import VehicleFile

__all__ = [
    "add_vehicle_commands",
    "add_vehicle_option",
    "vehicle_from_args",
    "resolve_profile",
    "cmd_vehicle_show",
]

#: The names of :data:`replan.vehicle_file.SHIPPED_VEHICLES`, for the help texts (a test
#: checks that they agree).
SHIPPED_NAMES = ("tri-ton",)
_SHIPPED = ", ".join(SHIPPED_NAMES)


def cmd_vehicle_show(args: argparse.Namespace) -> int:
    """``replan vehicle show [FILE]``: print the vehicle, normalised, with derived figures."""
    from replan.vehicle_file import describe_vehicle, load_vehicle, vehicle_file_path

    print(describe_vehicle(load_vehicle(vehicle_file_path(args.file))), end="")
    return 0


def add_vehicle_commands(sub: argparse._SubParsersAction) -> None:
    """Add the ``vehicle`` command group to ``replan``'s subcommands ``sub``: ``vehicle show``."""
    p = sub.add_parser(
        "vehicle",
        help="vehicles described in TOML files",
        description="Vehicles described in TOML files (the layout: replan/vehicle_file.py).",
    )
    group = p.add_subparsers(dest="vehicle_command", required=True)
    show = group.add_parser(
        "show",
        help="print a vehicle file, normalised, with derived figures",
        description="Print a vehicle file as it is read (normalised TOML), with the hull's "
        "reach, the turn radius and each camera's footprint at the altitude window's bounds.",
    )
    show.add_argument(
        "file",
        metavar="FILE",
        nargs="?",
        default=None,
        help=f"a vehicle TOML file, or a shipped vehicle ({_SHIPPED}); default tri-ton",
    )
    show.set_defaults(func=cmd_vehicle_show)


def add_vehicle_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--vehicle FILE`` (default: the shipped Tri-TON); read it with
    :func:`vehicle_from_args`."""
    parser.add_argument(
        "--vehicle",
        metavar="FILE",
        default=None,
        help=f"the vehicle: a TOML file (replan vehicle show FILE) or a shipped one ({_SHIPPED}); "
        "default tri-ton",
    )


def vehicle_from_args(args: argparse.Namespace) -> VehicleFile:
    """The vehicle file named by :func:`add_vehicle_option`'s ``--vehicle``, read.

    Raises
    ------
    FileNotFoundError, KeyError, ValueError
        See :func:`replan.vehicle_file.load_vehicle`.
    """
    from replan.vehicle_file import load_vehicle, vehicle_file_path

    return load_vehicle(vehicle_file_path(args.vehicle))


def resolve_profile(
    explicit: str | ErrorProfile | None, vehicle: VehicleFile, default: str | ErrorProfile
) -> str | ErrorProfile:
    """The error profile a command runs in: ``explicit`` (a ``--profile`` given), else the
    vehicle file's ``[errors]`` profile, else ``default`` (the command's)."""
    if explicit is not None:
        return explicit
    if vehicle.profile is not None:
        return vehicle.profile
    return default
