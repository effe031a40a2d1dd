"""The `loki` command's subcommands, a module each: `add_parser(sub)` declares its options
beside `main(args)`, which does the work (`loki_gym.cli` dispatches and reports errors)."""

from loki_gym.commands import (
    compose,
    discover,
    generate,
    play,
    recipe,
    run,
    screenshot,
    train,
    verify,
    view,
)

#: In the order `loki --help` lists them.
COMMANDS = (run, generate, discover, play, compose, view, train, verify, recipe, screenshot)
