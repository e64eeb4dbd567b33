"""An attacker on the vehicle's network, written against nothing but Zenoh's
own Python client and the schema file: it forges the holder's identity,
fuzzes `cmd` and `control`, and floods `cmd`, then prints what it saw as JSON.

    attacker.py PROTO_DIR ENDPOINT VEHICLE_ID [--fuzz N] [--flood-hz HZ]
        [--flood-seconds S] [--tls-dir DIR [--principal NAME]] [--blind]

With --tls-dir it speaks TLS, trusting DIR/ca.pem and, given --principal,
presenting DIR/<principal>.pem (a valid certificate, but not a station's).
--blind attacks without first seeing a state (it may see none) and forges
station1's identity.
"""

import argparse
import json
import pathlib
import random
import sys
import time

import zenoh

# The schema loader of the protocol's own cross-check, so this knows the
# wire format from ptgc.proto alone.
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "protocol/tests/python"))
from cross_check import load_schema  # noqa: E402

U64_MAX = 2**64 - 1


def envelope(schema, **body):
    message = schema.Envelope(**body)
    message.version.major = 1
    message.version.minor = 1
    return message.SerializeToString()


class Attacker:
    def __init__(self, schema, endpoint, vehicle, tls_dir=None, principal=None):
        config = zenoh.Config()
        config.insert_json5("mode", json.dumps("peer"))
        config.insert_json5("connect/endpoints", json.dumps([endpoint]))
        config.insert_json5("scouting/multicast/enabled", "false")
        if tls_dir is not None:
            tls = {"root_ca_certificate": f"{tls_dir}/ca.pem", "verify_name_on_connect": True}
            if principal is not None:
                tls.update({
                    "connect_certificate": f"{tls_dir}/{principal}.pem",
                    "connect_private_key": f"{tls_dir}/{principal}.key",
                    "enable_mtls": True,
                })
            config.insert_json5("transport/link/tls", json.dumps(tls))
        self.schema = schema
        self.session = zenoh.open(config)
        self.cmd = f"teleop/{vehicle}/cmd"
        self.control = f"teleop/{vehicle}/control"
        self.states = self.session.declare_subscriber(f"teleop/{vehicle}/state")

    def neighbours(self):
        """How many peers and routers this session has a link to: 0 where
        every connection attempt failed (a TLS handshake refused)."""
        info = self.session.info
        return len(list(info.peers_zid())) + len(list(info.routers_zid()))

    def states_seen(self):
        """How many states arrived and were not read yet."""
        seen = 0
        while self.states.try_recv() is not None:
            seen += 1
        return seen

    def state(self, timeout=5.0):
        """The newest state the vehicle published."""
        deadline = time.monotonic() + timeout
        newest = None
        while time.monotonic() < deadline:
            sample = self.states.try_recv()
            if sample is None:
                if newest is not None:
                    return newest
                time.sleep(0.01)
                continue
            parsed = self.schema.Envelope()
            parsed.ParseFromString(sample.payload.to_bytes())
            newest = parsed.vehicle_state
        sys.exit("no state from the vehicle")

    def ask(self, request):
        """Sends a control request; the vehicle's replies (status, reason, token)."""
        replies = []
        for reply in self.session.get(
            self.control, payload=envelope(self.schema, control_request=request), timeout=2.0
        ):
            if reply.ok is None:
                continue
            parsed = self.schema.Envelope()
            parsed.ParseFromString(reply.ok.payload.to_bytes())
            r = parsed.control_reply
            replies.append({
                "status": self.schema.ReplyStatus.Name(r.status),
                "reason": r.reason,
                "lease_token": r.lease_token,
            })
        return replies

    def forge(self, holder, echo_ns):
        """The holder's identity without its token: mode, release, e-stop
        release and a claim, then the one-packet lockout command echoing
        `echo_ns`."""
        s = self.schema
        actions = {
            "set_mode": {"set_mode": s.SetMode(mode=s.CONTROL_MODE_DC)},
            "release": {"release": s.ReleaseControl()},
            "release_e_stop": {"release_e_stop": s.ReleaseEStop()},
            "claim": {"claim": s.ClaimControl()},
        }
        forged = {}
        for i, (name, action) in enumerate(actions.items()):
            request = s.ControlRequest(station_id=holder, request_id=900 + i, **action)
            forged[name] = self.ask(request)
        lockout = s.Command(
            station_id=holder, seq=U64_MAX, station_stamp_ns=1, steering=1.0, throttle=1.0,
            echo=s.Echo(vehicle_stamp_ns=echo_ns, held_ns=0), deadman=True,
        )
        self.session.put(self.cmd, envelope(s, command=lockout))
        forged["lockout_sent"] = True
        return forged

    def fuzz(self, count, seed=7):
        """Random and mutated payloads on cmd and control."""
        rng = random.Random(seed)
        s = self.schema
        valid = [
            envelope(s, command=s.Command(station_id="station1", seq=5, throttle=0.5,
                                          echo=s.Echo(vehicle_stamp_ns=10**9))),
            envelope(s, control_request=s.ControlRequest(
                station_id="station1", request_id=1, set_mode=s.SetMode(mode=1))),
        ]
        for i in range(count):
            if i % 2:
                payload = bytes(rng.getrandbits(8) for _ in range(rng.randrange(0, 256)))
            else:
                mutated = bytearray(rng.choice(valid))
                for _ in range(rng.randrange(1, 6)):
                    mutated[rng.randrange(len(mutated))] = rng.getrandbits(8)
                payload = bytes(mutated)
            if i % 3:
                self.session.put(self.cmd, payload)
            else:
                # No waiting for the answer: a fuzzer does not.
                self.session.get(self.control, lambda _reply: None, payload=payload, timeout=0.5)
        return count

    def flood(self, hz, seconds):
        """Commands from another station at `hz` for `seconds`."""
        s = self.schema
        period = 1.0 / hz
        start = time.monotonic()
        sent = 0
        while time.monotonic() - start < seconds:
            command = s.Command(station_id="rogue", seq=sent + 1, throttle=1.0, deadman=True,
                                echo=s.Echo(vehicle_stamp_ns=10**9))
            self.session.put(self.cmd, envelope(s, command=command),
                             congestion_control=zenoh.CongestionControl.DROP)
            sent += 1
            ahead = start + sent * period - time.monotonic()
            if ahead > 0:
                time.sleep(ahead)
        return sent, sent / (time.monotonic() - start)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("proto_dir")
    parser.add_argument("endpoint")
    parser.add_argument("vehicle")
    parser.add_argument("--fuzz", type=int, default=20_000)
    parser.add_argument("--flood-hz", type=float, default=10_000.0)
    parser.add_argument("--flood-seconds", type=float, default=5.0)
    parser.add_argument("--tls-dir")
    parser.add_argument("--principal")
    parser.add_argument("--blind", action="store_true")
    args = parser.parse_args()
    try:
        attacker = Attacker(load_schema(args.proto_dir), args.endpoint, args.vehicle,
                            args.tls_dir, args.principal)
    except zenoh.ZError as e:
        print(json.dumps({"connected": False, "error": str(e)}))
        return
    if args.blind:
        time.sleep(2.0)
        holder, echo_ns = "station1", 10**9
    else:
        before = attacker.state(timeout=30.0)
        holder, echo_ns = before.controller_id, before.vehicle_stamp_ns
    forged = attacker.forge(holder, echo_ns)
    fuzzed = attacker.fuzz(args.fuzz)
    flooded, rate = attacker.flood(args.flood_hz, args.flood_seconds)
    neighbours = attacker.neighbours()
    report = {
        # The session opened; connected means it reached someone.
        "connected": neighbours > 0,
        "neighbours": neighbours,
        "holder_before": holder,
        "forged": forged,
        "fuzzed": fuzzed,
        "flooded": flooded,
        "flood_rate_hz": rate,
    }
    if args.blind:
        report["states_seen"] = attacker.states_seen()
    else:
        after = attacker.state()
        report.update({
            "holder_after": after.controller_id,
            "mode_after": attacker.schema.ControlMode.Name(after.mode),
            "safety_after": attacker.schema.SafetyState.Name(after.safety),
        })
    print(json.dumps(report))
    attacker.session.close()


if __name__ == "__main__":
    main()
