"""A small Foxglove WebSocket client for the tests (the ``websockets`` package, subprotocol
``foxglove.sdk.v1``): written from the protocol's specification, independently of hilsplc's server
code, so that the tests check what a real viewer would see."""
from __future__ import annotations

import json
import struct
import time
from typing import Any

from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"


class FoxgloveClient:
    def __init__(self, url: str, *, timeout: float = 10.0):
        self._connection = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=timeout, max_size=None)
        self.ws = self._connection.__enter__()  # websockets wants a context manager: entered here, left in close()
        self.timeout = timeout
        self.server_info: dict[str, Any] = {}
        self.channels: dict[str, dict[str, Any]] = {}
        self.messages: dict[int, list[tuple[int, Any]]] = {}
        self.statuses: list[dict[str, Any]] = []
        self.parameter_values: list[dict[str, Any]] = []
        self._subs: dict[int, str] = {}
        self._next = 1

    def close(self) -> None:
        self._connection.__exit__(None, None, None)

    def __enter__(self) -> FoxgloveClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _take(self, msg: Any) -> None:
        if isinstance(msg, bytes):
            op = msg[0]
            if op == 0x01:
                sub_id, log_time = struct.unpack_from("<IQ", msg, 1)
                self.messages.setdefault(sub_id, []).append((log_time, json.loads(msg[13:])))
            return
        data = json.loads(msg)
        op = data.get("op")
        if op == "serverInfo":
            self.server_info = data
        elif op == "advertise":
            for ch in data["channels"]:
                self.channels[ch["topic"]] = ch
        elif op == "status":
            self.statuses.append(data)
        elif op == "parameterValues":
            self.parameter_values.append(data)

    def pump(self, seconds: float) -> None:
        """Read whatever arrives for ``seconds``."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                self._take(self.ws.recv(timeout=left))
            except TimeoutError:
                return

    def until(self, pred: Any, what: str) -> None:
        end = time.monotonic() + self.timeout
        while not pred():
            left = end - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no {what} within {self.timeout} s")
            try:
                self._take(self.ws.recv(timeout=left))
            except TimeoutError:
                pass

    def subscribe(self, topic: str) -> int:
        self.until(lambda: topic in self.channels, f"advertisement of {topic}")
        sub = self._next
        self._next += 1
        self._subs[sub] = topic
        channel = self.channels[topic]["id"]
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": sub, "channelId": channel}]}))
        return sub

    def unsubscribe(self, sub: int) -> None:
        self.ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [sub]}))

    def get_parameters(self, names: list[str]) -> dict[str, Any]:
        rid = f"get{self._next}"
        self._next += 1
        self.ws.send(json.dumps({"op": "getParameters", "parameterNames": names, "id": rid}))
        self.until(lambda: any(p.get("id") == rid for p in self.parameter_values), "parameterValues")
        reply = next(p for p in self.parameter_values if p.get("id") == rid)
        return {p["name"]: p.get("value") for p in reply["parameters"]}

    def set_parameters(self, values: dict[str, Any]) -> dict[str, Any]:
        rid = f"set{self._next}"
        self._next += 1
        self.ws.send(json.dumps({"op": "setParameters", "parameters": [{"name": k, "value": v}
                                                                        for k, v in values.items()], "id": rid}))
        self.until(lambda: any(p.get("id") == rid for p in self.parameter_values), "parameterValues")
        reply = next(p for p in self.parameter_values if p.get("id") == rid)
        return {p["name"]: p.get("value") for p in reply["parameters"]}
