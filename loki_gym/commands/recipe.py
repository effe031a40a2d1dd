"""`loki recipe`: the kitchen recipe's departures from the toolkit's defaults, as a table."""

from __future__ import annotations

import argparse

HELP = "the kitchen recipe's departures from the toolkit's defaults (a Markdown table)"


def add_parser(sub) -> argparse.ArgumentParser:
    return sub.add_parser("recipe", help=HELP, description=HELP)


def main(args: argparse.Namespace) -> None:
    from loki_gym.recipe import deviations_table

    print(deviations_table())
