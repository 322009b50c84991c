"""The `lipsynch` subcommands by name, and the parser of each (`lipsynch.client.cli` runs them).

A command is found, and its module imported, only when asked for, so an
install without the client extra still offers `lipsynch server`. Commands
that run another command (`demo` runs `loopback`) build its parser here,
never through the entry point.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
from typing import Any

#: name -> (module, one-line summary). Commands whose module is absent are not offered.
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("lipsynch.client.commands.demo", "the headless loopback call on the bundled recording"),
    "call": ("lipsynch.client.commands.call", "join a call as one participant"),
    "analyst": ("lipsynch.client.commands.analyst", "make FUs for browser parties (the analysis service)"),
    "loopback": ("lipsynch.client.commands.loopback", "a two-party call through a local server, recorded"),
    "server": ("lipsynch.server.cli", "run the call relay (websockets)"),
    "token": ("lipsynch.server.auth.cli", "mint the token for a room"),
    "analyze": ("lipsynch.client.commands.analyze", "stream a recording through the phoneme analysis"),
    "eval": ("lipsynch.client.commands.eval", "score the analysis against reference alignments"),
    "label": ("lipsynch.client.commands.label", "label speech with phone times (forced alignment)"),
    "train": ("lipsynch.client.commands.train", "train the recogniser (development: the train extra)"),
    "devices": ("lipsynch.client.commands.devices", "list audio devices"),
    "simulate": ("lipsynch.client.commands.simulate", "sender, lossy link and receiver in one process"),
    "face": ("lipsynch.client.commands.face", "render the face: one pose, a contact sheet, a benchmark"),
    "model": ("lipsynch.client.commands.model", "fit the head to a photo and write it as a .face file"),
    "keyframes": ("lipsynch.client.commands.keyframes", "the paper's key frames and in-betweens for FUs"),
    "golden": ("lipsynch.client.commands.golden", "golden vectors of the receiver for the web participant"),
}

PROG = "lipsynch"


def available_commands() -> dict[str, tuple[str, str]]:
    out = {}
    for name, (module, summary) in COMMANDS.items():
        try:
            found = importlib.util.find_spec(module) is not None
        except ModuleNotFoundError:
            found = False
        if found:
            out[name] = (module, summary)
    return out


def command_parser(name: str) -> tuple[Any, argparse.ArgumentParser]:
    """The module of command `name` and its argument parser (ImportError if an extra is missing)."""
    module_name, summary = available_commands()[name]
    module = importlib.import_module(module_name)
    parser = argparse.ArgumentParser(
        prog=f"{PROG} {name}",
        description=(module.__doc__ or summary).strip(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    module.add_arguments(parser)
    return module, parser
