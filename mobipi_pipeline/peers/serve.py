"""The request loop every peer's policy server runs (``peers/*_policy_server.py``), in that peer's own
environment: replies on the original stdout (``peers/wire.py``), everything the library prints on stderr, the
first reply the server's ``info`` (or ``{"error": one line}`` where the checkpoint does not load), then one reply
per request (``{"op": name, "args": {...}}`` calls ``server.op_<name>(**args)``; a failure replies ``{"error"}``).
The server exits at the end of its input (``close``, or its parent's end of the pipe closing) and within a
second of its parent's death."""

from __future__ import annotations

import os
import sys

from mobipi_pipeline.peers.wire import recv, send
from mobipi_pipeline.process_control import follow_parent


def one_line(e: BaseException) -> str:
    return f"{type(e).__name__}: {' '.join(str(e).split()) or type(e).__name__}"


def serve(make_server) -> int:
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    inp = sys.stdin.buffer
    follow_parent()
    try:
        server = make_server()
    except Exception as e:
        send(out, {"error": one_line(e)})
        return 1
    send(out, {"info": server.info})
    while True:
        try:
            req = recv(inp)
        except EOFError:
            return 0
        op = req.get("op")
        if op == "close":
            send(out, {})
            return 0
        try:
            reply = getattr(server, f"op_{op}")(**req.get("args", {}))
        except Exception as e:
            reply = {"error": one_line(e)}
        send(out, reply)


def server_main(server_class, module: str, argv=None) -> int:
    """A policy server's command line (``python -m <module> CHECKPOINT [--device D] [--threads N]``): serve
    ``server_class(checkpoint, device, threads)``."""
    import argparse

    p = argparse.ArgumentParser(prog=f"python -m {module}")
    p.add_argument("checkpoint")
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    return serve(lambda: server_class(args.checkpoint, args.device, args.threads))


def with_mean_token(features):
    """(B, C, h, w) backbone features as (B, 1 + h*w, C) tokens, their mean first (as DINO's CLS stands first)."""
    import torch

    tok = features.flatten(2).transpose(1, 2)
    return torch.cat([tok.mean(1, keepdim=True), tok], 1).float().cpu().numpy()
