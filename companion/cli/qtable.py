"""`humaq qtable show FILE`: print a stored Q-table the way the paper's Fig. 12 shows one.

Rows are states with their decoded percepts (b1 b2 b3 rep for goal-seeking, zones for
obstacle-avoidance, fine/low for Hunger), columns the agent's actions, cells the Q values; the
greedy action of each row is starred. By default the most visited states are listed (the
table has 1024 goal states, most never seen). A summary gives visits and changed entries,
against an initial table when `--against` names one.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from companion.cli import EXIT_BAD_INPUT, EXIT_CODES_HELP, EXIT_OK, HelpFormatter
from companion.humaq.arbiters import N_JOINT_ACTIONS, decode_joint_action
from companion.humaq.learner import POLICY_SCHEMA
from companion.humaq.qtables import QTableError, read_header
from companion.humaq.states import (
    N_GOAL_STATES,
    decode_goal_state,
    decode_obstacle_state,
    split_goal_state,
)
from companion.humaq.tablediff import table_changes
from companion.tablefile import load_read_only

AGENTS = ("goal", "obstacle", "hunger")
AGENT_TITLES = {
    "goal": "Goal-seeking agent (light sensor)",
    "obstacle": "Obstacle-avoidance agent (ultrasonic sensor)",
    "hunger": "Hunger agent (battery)",
}
ACTION_LABELS = {
    "goal": [f"{45 * k}deg" for k in range(8)],  # Table III: rotate k*45 deg clockwise
    "obstacle": [f"speed{level}" for level in range(5)],  # Table VI levels
    "hunger": ["continue", "shutdown"],
}
JOINT_BEST_SHOWN = 3  # joint-action tables (41 columns) list the best few actions per state
PERCEPTS_WIDTH = 16  # the percepts column, wider only when a row needs it
CELL_WIDTH = 9


class CliError(Exception):
    """A user-facing problem: printed without a traceback."""


def main(argv: list[str] | None = None) -> int:
    """Entry point of `humaq qtable`; returns the process exit code (2: bad input)."""
    args = _parser().parse_args(argv)
    try:
        data = show_json(args.file, agents=args.agent, top=args.top, against=args.against)
        print(json.dumps(data) if args.json else _text(data), flush=True)
    except (CliError, QTableError) as exc:
        print(f"humaq qtable: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return EXIT_OK


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="humaq qtable", description=__doc__.splitlines()[0], formatter_class=HelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    show_p = sub.add_parser("show", help="print a Q-table file like the paper's Fig. 12",
                            epilog=EXIT_CODES_HELP, formatter_class=HelpFormatter)  # fmt: skip
    show_p.add_argument("file", help="a Q-table file (.npz) written by the companion")
    show_p.add_argument("--agent", choices=AGENTS, action="append", help="only this agent "
                        "(repeatable)")  # fmt: skip
    show_p.add_argument("--top", type=_positive_int, default=20, help="states listed per "
                        "agent, most visited first")  # fmt: skip
    show_p.add_argument("--against", metavar="INITIAL", help="count entries "
                        "increased/decreased vs this file")  # fmt: skip
    show_p.add_argument("--json", action="store_true", help="print one JSON object instead "
                        "of the table")  # fmt: skip
    return parser


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _load(path: str) -> dict[str, Any]:
    """A table file only read, holding a HuMAQ policy state."""
    try:
        state = load_read_only(Path(path))
    except QTableError as exc:
        raise CliError(str(exc)) from None
    agents = state.get("agents")
    if state.get("schema") != POLICY_SCHEMA or not isinstance(agents, dict):
        raise CliError(f"{path}: expected a HuMAQ policy state, got schema {state.get('schema')!r}")
    missing = [name for name in AGENTS if name not in agents]
    if missing:
        raise CliError(f"{path}: expected tables for {list(AGENTS)}, missing {missing}")
    return state


def show_json(
    path: str, agents: list[str] | None = None, top: int = 20, against: str | None = None
) -> dict[str, Any]:
    """What `humaq qtable show --json` prints: the summary and, per agent, the listed rows."""
    state, header = _load(path), read_header(path)
    changes = None
    if against is not None:
        reference = _load(against)
        if reference.get("arbiter") != state.get("arbiter"):
            raise CliError(
                f"{against}: expected tables of arbiter {state.get('arbiter')!r} like {path}, "
                f"got {reference.get('arbiter')!r}"
            )
        changes = table_changes(reference, state)
    out: dict[str, Any] = {
        "file": path,
        "format": header["format"],
        "version": header["version"],
        **{key: state.get(key) for key in ("arbiter", "runs_completed", "updates_total")},
        "meta": header.get("meta") or {},
        "agents": {},
    }
    for name in agents or AGENTS:
        entry = state["agents"][name]
        q, visits = np.asarray(entry["q"]), np.asarray(entry["visits"])
        agent: dict[str, Any] = {
            "states": int(q.shape[0]),
            "actions": int(q.shape[1]),
            "states_visited": int((visits.sum(axis=1) > 0).sum()),
            "entries_updated": int((visits > 0).sum()),
            "updates": int(visits.sum()),
            "rows": [
                {
                    "state": int(x),
                    "percepts": _percepts(name, int(x), q.shape[0]),
                    "visits": int(visits[x].sum()),
                    "q": [float(v) for v in q[x]],
                    "greedy": int(np.argmax(q[x])),
                }
                for x in _rows(visits, top)
            ],
        }
        if changes is not None:
            c = changes[name]
            counts = {"increased": c.increased, "decreased": c.decreased}
            agent["against"] = {"file": against, **counts, "total_changed": c.total_changed}
        out["agents"][name] = agent
    return out


def _text(data: dict[str, Any]) -> str:
    """The text `humaq qtable show` prints: `show_json`'s content as tables."""
    meta = ", ".join(f"{k}={v}" for k, v in sorted(data["meta"].items())) or "none"
    lines = [
        f"{data['file']}: {data['format']} v{data['version']}, arbiter {data['arbiter']}",
        f"runs completed {data['runs_completed']}, updates {data['updates_total']}; meta: {meta}",
    ]
    for name, agent in data["agents"].items():
        lines += [
            "",
            f"{AGENT_TITLES[name]}: {agent['states']} states x {agent['actions']} actions; "
            f"{agent['states_visited']} states visited, {agent['entries_updated']} entries "
            f"updated, {agent['updates']} updates",
        ]
        if "against" in agent:
            c = agent["against"]
            lines.append(
                f"  vs {c['file']}: value increased {c['increased']}, decreased "
                f"{c['decreased']}, total change {c['total_changed']}"
            )
        lines += _table(name, agent)
    return "\n".join(lines)


def _percepts(name: str, state: int, n_states: int) -> str:
    if name == "goal":
        clearance, base = split_goal_state(state)
        text = "b={} {} {} rep={}".format(*decode_goal_state(base))
        return text if n_states <= N_GOAL_STATES else f"{text} c={clearance}"
    if name == "obstacle":
        return "z={} {} {} rep={}".format(*decode_obstacle_state(state))
    return "battery low" if state else "battery fine"


def _rows(visits: np.ndarray, top: int) -> np.ndarray:
    """Most visited states first (ties: lower state); unvisited tables list the first ones."""
    per_state = visits.sum(axis=1)
    order = np.lexsort((np.arange(per_state.size), -per_state))
    visited = order[per_state[order] > 0]
    return (visited if visited.size else order)[:top]


def _table(name: str, agent: dict[str, Any]) -> list[str]:
    rows = agent["rows"]
    joint = agent["actions"] == N_JOINT_ACTIONS
    labels = ["best joint actions"] if joint else ACTION_LABELS[name][: agent["actions"]]
    pw = max([PERCEPTS_WIDTH, *(len(r["percepts"]) for r in rows)])
    head = f"  {'state':>5}  {'percepts':<{pw}} {'visits':>6}  " + " ".join(
        f"{label:>{CELL_WIDTH}}" for label in labels
    )
    out = [head, "  " + "-" * (len(head) - 2)]
    for r in rows:
        q = r["q"]
        if joint:
            best = np.argsort(-np.asarray(q), kind="stable")[:JOINT_BEST_SHOWN]
            cells = ", ".join(f"{_joint_label(int(a))}={q[a]:.2f}" for a in best)
        else:
            cells = " ".join(f"{v:>{CELL_WIDTH - 1}.2f}{'*' if a == r['greedy'] else ' '}"
                             for a, v in enumerate(q))  # fmt: skip
        out.append(f"  {r['state']:>5}  {r['percepts']:<{pw}} {r['visits']:>6}  {cells}")
    out.append(f"  ({len(rows)} of {agent['states']} states shown; * = greedy action)")
    if name == "goal" and agent["states"] > N_GOAL_STATES:
        out.append("  (c = the clearance class of b1's range: [humaq.ranks] b1_clearance_edges_cm)")
    if name == "hunger":
        out.append(
            "  (while the battery is fine the policy never shuts down unless "
            "[humaq.hunger] allow_shutdown_when_fine = true)"
        )
    return out


def _joint_label(action: int) -> str:
    decoded = decode_joint_action(action)
    return "shutdown" if decoded is None else f"{45 * decoded[0]}deg/speed{decoded[1]}"
