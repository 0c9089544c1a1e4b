# uada's Gymnasium bridge: steps K Gymnasium environments for the Rust side.
#
# Run as `python -c <this file> ENV_ID K`; the binary embeds this file. The
# protocol is frames on stdin/stdout, each `u32 length (LE) | payload`.
# Replies start with a tag byte: b"H" hello (JSON), b"O" ok (binary), b"E"
# error (UTF-8 text, after which the bridge exits 1).
# Requests:
#   b"R" | u32 n | n x (u32 index, u64 seed)        -> b"O" | n*od f64 obs
#   b"S" | u32 n | n x u32 index | n*ad f32 actions  -> b"O" | per env:
#        od f64 obs, f64 reward, u8 terminated, u8 truncated
#   b"Q" or end of stdin                             -> exit 0
import json
import os
import signal
import struct
import sys

# Stray prints from libraries must not corrupt the framing: keep a private
# copy of stdout for frames and point fd 1 at stderr.
_out = os.fdopen(os.dup(1), "wb", buffering=0)
os.dup2(2, 1)
_in = os.fdopen(os.dup(0), "rb", buffering=0)

# The parent handles Ctrl-C; this child ends when the parent closes its
# stdin (on exit, on failure, or when the parent is killed).
signal.signal(signal.SIGINT, signal.SIG_IGN)


def send(tag, payload):
    _out.write(struct.pack("<I", len(payload) + 1) + tag + payload)


def fail(msg):
    send(b"E", msg.encode("utf-8", "replace"))
    sys.exit(1)


def read_exact(n):
    buf = bytearray()
    while len(buf) < n:
        chunk = _in.read(n - len(buf))
        if not chunk:
            return None
        buf += chunk
    return bytes(buf)


def bounds(values):
    # JSON has no infinity: unbounded ends travel as null.
    return [float(v) if abs(float(v)) != float("inf") else None for v in values]


def main():
    env_id, k = sys.argv[1], int(sys.argv[2])
    try:
        import gymnasium as gym
    except ImportError as e:
        fail("missing:gymnasium:%s" % e)
    import numpy as np

    try:
        envs = [gym.make(env_id) for _ in range(k)]
    except (gym.error.DependencyNotInstalled, ImportError) as e:
        if "mujoco" in str(e).lower():
            fail("missing:mujoco:%s" % e)
        fail("make:%s: %s" % (type(e).__name__, e))
    except (gym.error.NameNotFound, gym.error.VersionNotFound, gym.error.NamespaceNotFound, gym.error.UnregisteredEnv) as e:
        fail("unknown:%s" % e)
    except Exception as e:
        fail("make:%s: %s" % (type(e).__name__, e))
    e0 = envs[0]
    spaces = {}
    for name, sp in (("observation", e0.observation_space), ("action", e0.action_space)):
        if not isinstance(sp, gym.spaces.Box) or len(sp.shape) != 1:
            fail("space:%s space is %r; uada needs a one-dimensional Box" % (name, sp))
        spaces[name] = sp
    obs_sp, act_sp = spaces["observation"], spaces["action"]
    od, ad = obs_sp.shape[0], act_sp.shape[0]
    spec = e0.spec
    hello = {
        "id": env_id,
        "obs_dim": od,
        "act_dim": ad,
        "obs_low": bounds(obs_sp.low),
        "obs_high": bounds(obs_sp.high),
        "act_low": bounds(act_sp.low),
        "act_high": bounds(act_sp.high),
        "act_dtype": str(act_sp.dtype),
        "max_episode_steps": spec.max_episode_steps if spec is not None else None,
        "gymnasium": gym.__version__,
    }
    send(b"H", json.dumps(hello).encode())
    act_dtype = act_sp.dtype
    while True:
        head = read_exact(4)
        if head is None:
            return
        (length,) = struct.unpack("<I", head)
        msg = read_exact(length)
        if msg is None:
            return
        tag, body = msg[:1], msg[1:]
        if tag == b"Q":
            return
        (n,) = struct.unpack_from("<I", body, 0)
        if tag == b"R":
            pairs = struct.unpack_from("<" + "IQ" * n, body, 4)
            parts = []
            for j in range(n):
                obs, _ = envs[pairs[2 * j]].reset(seed=pairs[2 * j + 1])
                parts.append(np.asarray(obs, dtype=np.float64).tobytes())
            send(b"O", b"".join(parts))
        elif tag == b"S":
            idx = struct.unpack_from("<%dI" % n, body, 4)
            acts = np.frombuffer(body, dtype="<f4", count=n * ad, offset=4 + 4 * n).reshape(n, ad)
            parts = []
            for j in range(n):
                try:
                    obs, r, term, trunc, _ = envs[idx[j]].step(acts[j].astype(act_dtype))
                except Exception as e:
                    fail("step:environment %d: %s: %s" % (idx[j], type(e).__name__, e))
                parts.append(np.asarray(obs, dtype=np.float64).tobytes())
                parts.append(struct.pack("<dBB", float(r), bool(term), bool(trunc)))
            send(b"O", b"".join(parts))
        else:
            fail("protocol:unknown request tag %r" % tag)


main()
