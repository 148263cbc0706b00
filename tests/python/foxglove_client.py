"""An independent Foxglove WebSocket client (pip install websockets), not the SDK.

Usage: foxglove_client.py PORT. Connects to ws://127.0.0.1:PORT with the SDK's
subprotocol, collects the advertised channels, subscribes to a few, decodes their JSON
messages, sends a malformed message and reads the server's answer, then opens a second
client that subscribes to everything and never reads (a stalled viewer) while the first
goes on receiving. Prints JSON: {"channels": {topic: {...}}, "received": {topic: n},
"samples": {topic: message}, "after_garbage": status, "received_while_stalled": n,
"resubscribed": [topic refused as unknown at first]}.

foxglove_client.py PORT --stall SECONDS: only the stalled viewer — subscribes to every
channel, then reads nothing for SECONDS (or until the server goes away). Prints JSON:
{"subscribed": n}.
"""

import asyncio
import json
import socket
import struct
import sys

import websockets

SUBPROTOCOL = "foxglove.sdk.v1"
WANTED = ["/machine_state", "/force_estimate", "/supervisor/status"]


async def connect(port):
    for _ in range(300):
        try:
            # A stalled connection never answers the closing handshake: do not wait the
            # default 10 s for it when done.
            return await websockets.connect(
                f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], max_size=None,
                close_timeout=1,
            )
        except OSError:
            await asyncio.sleep(0.1)
    raise SystemExit(f"no server on port {port}")


async def advertised(ws, wanted, seconds):
    channels = {}
    loop = asyncio.get_running_loop()
    end = loop.time() + seconds
    while loop.time() < end and not all(t in channels for t in wanted):
        try:
            message = await asyncio.wait_for(ws.recv(), end - loop.time())
        except asyncio.TimeoutError:
            break
        if isinstance(message, str):
            data = json.loads(message)
            if data.get("op") == "advertise":
                for c in data["channels"]:
                    channels[c["topic"]] = c
    return channels


async def main(port):
    ws = await connect(port)
    channels = await advertised(ws, WANTED, 30)
    missing = [t for t in WANTED if t not in channels]
    if missing:
        raise SystemExit(f"not advertised: {missing} (advertised: {sorted(channels)})")
    subscriptions = {i + 1: channels[t]["id"] for i, t in enumerate(WANTED)}
    topic_of = {i + 1: t for i, t in enumerate(WANTED)}

    async def subscribe(subs):
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": sub, "channelId": subscriptions[sub]} for sub in subs]}))

    await subscribe(subscriptions)
    # foxglove 0.30.3's server sends a channel's advertisement before it files the channel
    # as advertised to the client: a subscribe that answers the advertisement at once can
    # be refused as "Unknown channel ID: N" (seen on a loaded machine). A client asks again.
    resubscribed = []
    received = {t: 0 for t in WANTED}
    samples = {}

    async def receive(seconds, until=lambda: False):
        loop = asyncio.get_running_loop()
        end = loop.time() + seconds
        texts = []
        while loop.time() < end and not until():
            try:
                message = await asyncio.wait_for(ws.recv(), max(end - loop.time(), 0.01))
            except asyncio.TimeoutError:
                break
            if isinstance(message, bytes) and message[0] == 1:
                _, sub, _ = struct.unpack_from("<BIQ", message)
                topic = topic_of.get(sub)
                if topic:
                    received[topic] += 1
                    samples.setdefault(topic, json.loads(message[13:]))
            elif isinstance(message, str):
                text = json.loads(message)
                refused = text.get("message", "") if text.get("op") == "status" else ""
                if text.get("op") == "advertise":
                    channels.update((c["topic"], c) for c in text["channels"])
                elif refused.startswith("Unknown channel ID: "):
                    channel = int(refused.rsplit(" ", 1)[1])
                    subs = [sub for sub, chan in subscriptions.items() if chan == channel]
                    resubscribed.extend(topic_of[sub] for sub in subs)
                    await asyncio.sleep(0.05)
                    await subscribe(subs)
                else:
                    texts.append(text)
        return texts

    # Every channel is advertised from the viewer's start: the first messages come once
    # the set runs.
    await receive(60, until=lambda: all(received.values()))
    await receive(2)
    await ws.send("this is not a protocol message")
    after = [t for t in await receive(1) if t.get("op") == "status"]
    # A second client subscribes to everything and stalls.
    stalled = await connect(port)
    everything = await advertised(stalled, [], 2)
    everything.update(channels)
    await stalled.send(json.dumps({"op": "subscribe", "subscriptions": [
        {"id": i + 1, "channelId": c["id"]} for i, c in enumerate(everything.values())]}))
    before = sum(received.values())
    await receive(2)
    result = {
        "channels": {t: {k: c[k] for k in ("schemaName", "schemaEncoding", "encoding")}
                     | {"schema_bytes": len(c.get("schema", ""))} for t, c in channels.items()},
        "received": received,
        "samples": samples,
        "after_garbage": after[0] if after else None,
        "received_while_stalled": sum(received.values()) - before,
        "resubscribed": resubscribed,
    }
    print(json.dumps(result))
    await stalled.close()
    await ws.close()


async def stall(port, seconds):
    # A queue of one frame and a small socket buffer: once they are full the client reads
    # nothing more, so the server's sends back up as a stalled viewer's would.
    for _ in range(300):
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        try:
            sock.connect(("127.0.0.1", port))
        except OSError:
            sock.close()
            await asyncio.sleep(0.1)
            continue
        ws = await websockets.connect(
            f"ws://127.0.0.1:{port}", sock=sock, subprotocols=[SUBPROTOCOL],
            max_size=None, max_queue=1)
        break
    else:
        raise SystemExit(f"no server on port {port}")
    channels = await advertised(ws, WANTED, 30)
    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
        {"id": i + 1, "channelId": c["id"]} for i, c in enumerate(channels.values())]}))
    print(json.dumps({"subscribed": len(channels)}), flush=True)
    try:
        await asyncio.wait_for(ws.wait_closed(), seconds)
    except asyncio.TimeoutError:
        pass


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[2] == "--stall":
        asyncio.run(stall(int(sys.argv[1]), float(sys.argv[3])))
    else:
        asyncio.run(main(int(sys.argv[1])))
