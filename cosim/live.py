"""A run served live to Foxglove over its WebSocket protocol while it runs (``cosim run --live``).

The co-simulation runs far faster than real time; a live view paces the messages to the
wall clock (simulation time = wall time since the start, times ``speed``) so the arm moves
at its own pace in Foxglove's 3D panel. The messages are exactly those of the run log, same
topics, schemas and log times (simulation time), handed to the WebSocket server of
Foxglove's SDK (``foxglove-sdk``) as they are written: Foxglove's *Open connection* →
*Foxglove WebSocket* → ``ws://localhost:8765`` shows the run with the layout of the log.
"""

from __future__ import annotations

import time

import numpy as np

from .mcap_log import HEADER_SIZE, MessageBlock

__all__ = ["DEFAULT_PORT", "LiveView"]

#: Port of Foxglove's WebSocket connection by default.
DEFAULT_PORT = 8765
#: A live view sleeps only when it is this far ahead of the wall clock, s.
_SLACK = 0.005


class LiveView:
    """The WebSocket server of a run and its channels, fed block by block by the log writer.

    Parameters
    ----------
    port : int
        TCP port on ``host`` (0: any free port, see :attr:`port`).
    speed : float
        Simulated seconds per wall-clock second.
    host : str
        Interface to listen on (localhost by default: a run is not published to the network).
    """

    def __init__(self, port: int = DEFAULT_PORT, speed: float = 1.0, host: str = "127.0.0.1"):
        import foxglove

        self._foxglove = foxglove
        self.speed = float(speed)
        self._context = foxglove.Context()
        self._server = foxglove.start_server(name="sensorless", host=host, port=port, context=self._context)
        self.port = self._server.port
        self._channels: dict[int, object] = {}
        self._start: float | None = None

    def register(self, schemas, channels) -> None:
        """Advertise the log's channels (``mcap.records`` Schema and Channel lists)."""
        by_id = {s.id: s for s in schemas}
        for ch in channels:
            schema = by_id[ch.schema_id]
            self._channels[ch.id] = self._foxglove.Channel(
                ch.topic, message_encoding=ch.message_encoding, context=self._context,
                schema=self._foxglove.Schema(name=schema.name, encoding=schema.encoding, data=schema.data))

    def send(self, block: MessageBlock) -> None:
        """Publish the messages of ``block`` (log-time order), each once the wall clock reaches its time."""
        if not len(block.ends):
            return
        if self._start is None:
            self._start = time.monotonic() - int(block.log_times[0]) * 1e-9 / self.speed
        starts = np.concatenate([[0], block.ends[:-1]]) + HEADER_SIZE
        data = block.records.tobytes()
        for channel_id, ns, a, b in zip(block.channels.tolist(), block.log_times.tolist(), starts.tolist(),
                                        block.ends.tolist(), strict=True):
            ahead = self._start + ns * 1e-9 / self.speed - time.monotonic()
            if ahead > _SLACK:
                time.sleep(ahead)
            self._channels[channel_id].log(data[a:b], log_time=ns)

    def close(self) -> None:
        """Stop the server (idempotent)."""
        if self._server is not None:
            self._server.stop()
            self._server = None
