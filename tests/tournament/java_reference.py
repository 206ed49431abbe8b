"""Java bot-vs-bot games in the Java engine, the reference the JAX tournament is held to.

`java_game(map, bot0, bot1, limit)` plays `tests.Experimenter`'s loop (both bots choose on the
same state, issue player 0's action, then player 1's, cycle) on the Java objects directly, with
the unit IDs reset and the engine's static generators reseeded, and returns `(winner, cycles)`:
winner -1 for a draw or the cycle limit, as the tournament records it."""

from __future__ import annotations


def java_game(map_path: str, bot0: str, bot1: str, limit: int, seed: int = 0,
              utt_version: int = 1) -> tuple[int, int]:
    from jaxrts.env.maps import resolve_map_path
    from jaxrts.tournament.agents import make_java_bot
    from jaxrts.validation import oracle

    oracle.seed_java_random(seed)
    g = oracle.JavaGame(str(resolve_map_path(map_path)), utt_version)
    b0, b1 = make_java_bot(bot0, g.utt), make_java_bot(bot1, g.utt)
    gs = g.gs
    over = False
    while not over and gs.getTime() < limit:
        pa0 = b0.getAction(0, gs)
        pa1 = b1.getAction(1, gs)
        gs.issueSafe(pa0)
        gs.issueSafe(pa1)
        over = bool(gs.cycle())
    return (int(gs.winner()) if over else -1), int(gs.getTime())
