"""``motorace params``: show and list vehicle parameter files."""

from __future__ import annotations

import argparse
import dataclasses
import typing
from typing import Any

NAME = 'params'
HELP = 'show and list vehicle parameter files'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register ``params show`` and ``params list``."""
    sub = parser.add_subparsers(title='actions', metavar='<action>', required=True)
    show = sub.add_parser('show', help='print the validated parameters of a vehicle (SI)')
    show.add_argument('--vehicle', required=True, help='shipped name (tt2018) or YAML path')
    show.set_defaults(_run=_show, _render=_render_show)
    listing = sub.add_parser('list', help='list the shipped vehicles')
    listing.set_defaults(_run=_list)


def _show(args: argparse.Namespace) -> dict[str, Any]:
    from motorace.config import as_dict, resolve
    from motorace.io.params import load_vehicle

    vehicle = load_vehicle(args.vehicle)
    return {
        'file': str(resolve('vehicles', args.vehicle)),
        'vehicle': as_dict(vehicle),
        'descriptions': _descriptions(type(vehicle)),
    }


def _descriptions(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {
        f.name: _descriptions(hints[f.name])
        if dataclasses.is_dataclass(hints[f.name])
        else f.metadata.get('doc', '')
        for f in dataclasses.fields(cls)
    }


def _render_show(result: dict[str, Any]) -> str:
    lines = [f'# {result["file"]}']

    def walk(values: dict[str, Any], docs: dict[str, Any], prefix: str) -> None:
        for key, value in values.items():
            if isinstance(value, dict):
                walk(value, docs[key], f'{prefix}{key}.')
            else:
                lines.append(f'{prefix}{key} = {value}  # {docs[key]}')

    walk(result['vehicle'], result['descriptions'], '')
    return '\n'.join(lines)


def _list(args: argparse.Namespace) -> dict[str, Any]:
    from motorace.config import available

    return {'vehicles': available('vehicles')}
