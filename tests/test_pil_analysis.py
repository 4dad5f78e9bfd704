"""What `pendubot pil` makes of its inputs, without the cross tools: the static
worst-stack analysis on call graphs whose answer is known by hand (GCC's
-fcallgraph-info format), and the firmware's output turned into instruction counts."""
import json
import os
import subprocess
import sys

import pytest

from pendubot.target import pil
from pendubot.target.pil import worst_stack


def node(name, size):
    return f'node: {{ title: "{name}" label: "{name}\\nx.c:1:1\\n{size} bytes (static)" }}\n'


def edge(a, b):
    return f'edge: {{ sourcename: "{a}" targetname: "{b}" label: "x.c:2:2" }}\n'


# root -> a -> c -> d, root -> b -> c, b -> e; a <-> f (recursion), f -> g; c -> sin (libm)
GRAPH = (node("root", 10) + node("a", 20) + node("b", 5) + node("c", 30) + node("d", 1)
         + node("e", 100) + node("f", 7) + node("g", 200)
         + "".join(edge(x, y) for x, y in [("root", "a"), ("root", "b"), ("a", "c"), ("b", "c"),
                                            ("c", "d"), ("b", "e"), ("a", "f"), ("f", "a"),
                                            ("f", "g"), ("c", "sin")]))


def test_deepest_chain_cycles_and_external_calls(tmp_path):
    (tmp_path / "x.c.ci").write_text('graph: { title: "x.c"\n' + GRAPH + "}\n")
    r = worst_stack(tmp_path, root="root", recursion_bound=3)
    # by hand: root a f g = 10 + 20 + 7 + 200; the others are 115 (root b e) and 61
    assert r["without_recursion"] == 237 and r["chain"] == ["root", "a", "f", "g"]
    assert r["recursion_cycles"] == [["a", "f"]] and r["bytes_per_recursion_level"] == 27
    assert r["bound_if_depth"] == {"levels": 3, "bytes": 237 + 3 * 27}
    assert r["external_calls"] == ["sin"]


# root -> p, root -> r, p <-> r (recursion), p -> big, r -> small: the deepest chain
# without a repeat is root r p big = 10 + 30 + 20 + 100, reached only by entering the
# cycle at r; a search that keeps what it found for p on the way root p r misses it
CYCLE_ENTRY = (node("root", 10) + node("p", 20) + node("r", 30) + node("big", 100) + node("small", 1)
               + "".join(edge(x, y) for x, y in [("root", "p"), ("root", "r"), ("p", "r"), ("r", "p"),
                                                  ("p", "big"), ("r", "small")]))


def test_the_deepest_chain_whichever_way_the_cycle_is_entered(tmp_path):
    """Set order changes with the hash seed; the answer must not."""
    (tmp_path / "x.c.ci").write_text('graph: { title: "x.c"\n' + CYCLE_ENTRY + "}\n")
    code = ("import json, sys; from pendubot.target.pil import worst_stack; "
            "print(json.dumps(worst_stack(sys.argv[1], root='root')))")
    outs = {subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True,
                           check=True, env={**os.environ, "PYTHONHASHSEED": str(seed)}).stdout
            for seed in range(8)}
    assert len(outs) == 1
    r = json.loads(outs.pop())
    assert r["without_recursion"] == 160 and r["chain"] == ["root", "r", "p", "big"]
    assert r["bytes_per_recursion_level"] == 50


def test_the_timer_must_count_instructions():
    """Without -icount the board's timer follows the host's clock: refused, not reported."""
    lines = ["pil x daqp 1 0", "0.5 0 0 0 12", "cases", "calib 23030 2000000", "stack 480", "done 1 0"]
    with pytest.raises(RuntimeError, match="23030 ticks for 2000000 instructions"):
        pil.parse_output(lines, 1, 0)
    out = pil.parse_output(lines[:3] + ["calib 50000 2000000", "cap 5 100 3"] + lines[4:], 1, 0)
    assert out.loop[0, 4] == 12 * 40 and out.caps == [(5, 4000, 3)]


def test_nmpc_status_agreement_lets_only_solved_qps_part_in_iterations():
    """pil_nmpc.status_agreement: the outcomes must be equal everywhere; iteration counts may
    differ only where both QPs were solved (status 0), and those samples are listed."""
    import numpy as np
    from pendubot.target.pil_nmpc import status_agreement
    host = np.array([[0, 0, 5], [0, 0, 77], [1, 1, 50], [2, 2, 3]])
    same = status_agreement(host.copy(), host)
    assert same == {"statuses_identical": True, "iterations_apart": []}
    board = host.copy()
    board[1, 2] = 75                                   # a solved QP two iterations sooner
    assert status_agreement(board, host) == {"statuses_identical": True, "iterations_apart": [(1, 75, 77)]}
    board[2, 2] = 49                                   # a QP at its cap: not the same solve
    assert not status_agreement(board, host)["statuses_identical"]
    board = host.copy()
    board[3, 1] = 0                                    # another outcome
    assert not status_agreement(board, host)["statuses_identical"]
