"""A Foxglove WebSocket client for ``bench cpu --view``: it subscribes to every channel the
live view (pendubot_bringup.view) advertises and counts the messages that arrive, as the
Foxglove app would load the view with every panel open."""
from __future__ import annotations

import json
import re
import threading
import time
from typing import Dict, Optional

SUBPROTOCOL = 'foxglove.sdk.v1'   # what foxglove-sdk's server accepts
PORT_RE = re.compile(r'WebSocket server on ws://[^:\s]+:(\d+)')


def port_in(log_text: str) -> Optional[int]:
    """The view's port from its start-up line in a log."""
    m = PORT_RE.search(log_text)
    return int(m.group(1)) if m else None


class ViewClient(threading.Thread):
    """Connects to ws://127.0.0.1:PORT, subscribes to everything, counts messages per topic
    (``counts``, since the last ``reset()``) until ``stop()``; ``error`` says why it ended
    early."""

    def __init__(self, port: int):
        super().__init__(daemon=True)
        self.port = port
        self.counts: Dict[str, int] = {}
        self.error: Optional[str] = None
        self._topics: Dict[int, str] = {}
        self._done = threading.Event()
        self._t0 = time.monotonic()

    def reset(self) -> None:
        self.counts, self._t0 = {}, time.monotonic()

    def rates(self) -> Dict[str, float]:
        """Messages per second of each topic since the last reset."""
        dt = max(time.monotonic() - self._t0, 1e-9)
        return {t: n / dt for t, n in sorted(self.counts.items())}

    def stop(self) -> None:
        self._done.set()
        self.join(5.0)

    def run(self) -> None:
        from websockets.sync.client import connect
        try:
            with connect(f'ws://127.0.0.1:{self.port}', subprotocols=[SUBPROTOCOL],
                         max_size=None, max_queue=None, open_timeout=20) as ws:
                while not self._done.is_set():
                    try:
                        frame = ws.recv(timeout=0.2)
                    except TimeoutError:
                        continue
                    if isinstance(frame, bytes):
                        if frame[:1] == b'\x01':
                            topic = self._topics.get(int.from_bytes(frame[1:5], 'little'), '?')
                            self.counts[topic] = self.counts.get(topic, 0) + 1
                        continue
                    msg = json.loads(frame)
                    if msg.get('op') == 'advertise':
                        subs = []
                        for c in msg['channels']:
                            sid = len(self._topics)
                            self._topics[sid] = c['topic']
                            subs.append({'id': sid, 'channelId': c['id']})
                        ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))
        except Exception as exc:  # noqa: BLE001 - reported in the bench's table
            self.error = f'{type(exc).__name__}: {exc}'
