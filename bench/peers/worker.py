"""The peers' side of `illum bench --peers`, one process for the whole run.

illum sends one JSON request per line on standard input and reads one JSON answer per
line on standard output:
- `{"op": "warm", "case": DIR, "peer": NAME}` sets the peer up for the case (compiles,
  uploads), shades once and writes `DIR/radiance.NAME.f32`; answers `setup_ms` and `ms`;
- `{"op": "run", "case": DIR, "peer": NAME}` shades again; answers `ms`, the compute
  time with the data resident;
- `{"op": "drop", "case": DIR}` frees that case.
An answer is `{"ok": true, ...}` or `{"ok": false, "error": MESSAGE}`.
"""

import json
import sys
import traceback

from peers import PEERS, Case, timed


def main():
    cases, ready = {}, {}
    out = sys.stdout
    # Libraries print banners; keep standard output for the answers.
    sys.stdout = sys.stderr
    for line in sys.stdin:
        request = json.loads(line)
        try:
            answer = {"ok": True}
            key = (request.get("case"), request.get("peer"))
            if request["op"] == "warm":
                if key[0] not in cases:
                    cases[key[0]] = Case(key[0])
                case = cases[key[0]]
                holder = {}
                answer["setup_ms"] = timed(lambda: holder.setdefault("peer", PEERS[key[1]](case)))
                peer = holder["peer"]
                answer["ms"] = timed(peer.run)
                case.write(key[1], peer.image())
                ready[key] = peer
            elif request["op"] == "run":
                answer["ms"] = timed(ready[key].run)
            elif request["op"] == "drop":
                cases.pop(key[0], None)
                for k in [k for k in ready if k[0] == key[0]]:
                    del ready[k]
            else:
                raise ValueError(f"unknown op {request['op']!r}")
        except Exception as e:  # the peer failed: illum reports it, the run goes on
            traceback.print_exc(file=sys.stderr)
            answer = {"ok": False, "error": f"{type(e).__name__}: {e}"}
        out.write(json.dumps(answer) + "\n")
        out.flush()


if __name__ == "__main__":
    main()
