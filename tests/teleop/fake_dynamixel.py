"""A fake Dynamixel Protocol 2.0 servo chain behind a pseudo-terminal, for testing the real bus code without hardware.

`FakeDynamixelPort(models)` opens a pty; `port.path` is the serial device to give `DynamixelMotorsBus`. A thread
answers PING, READ, WRITE, SYNC_READ and SYNC_WRITE from per-servo control tables (bytearrays). The CRC comes from
dynamixel-sdk itself.

dynamixel-sdk waits for a reply `2 * port_handler.LATENCY_TIMER + 2` ms (34 ms: a USB adapter's latency timer);
a fake answers from a Python thread, which can miss that when other threads of the test process or other processes
hold the GIL or both cores. `allow_for_a_loaded_machine(monkeypatch)` raises the allowance to `FAKE_LATENCY_TIMER_MS`
for the test's duration: a reply is still read as soon as it is whole, so only a late reply waits longer.
"""

import os
import select
import threading
import tty

from dynamixel_sdk import port_handler
from dynamixel_sdk.protocol2_packet_handler import Protocol2PacketHandler
from lerobot.motors.dynamixel.tables import MODEL_CONTROL_TABLE, MODEL_NUMBER_TABLE

HEADER = bytes([0xFF, 0xFF, 0xFD, 0x00])
BROADCAST_ID = 0xFE
PING, READ, WRITE, SYNC_READ, SYNC_WRITE, STATUS = 0x01, 0x02, 0x03, 0x82, 0x83, 0x55
_crc = Protocol2PacketHandler().updateCRC
FAKE_LATENCY_TIMER_MS = 1000
"""The latency allowance for fake ports: a packet times out after about 2 s instead of 34 ms."""


def allow_for_a_loaded_machine(monkeypatch) -> None:
    """Give the fake's thread `FAKE_LATENCY_TIMER_MS` to answer, however busy the machine (see the module's doc)."""
    monkeypatch.setattr(port_handler, "LATENCY_TIMER", FAKE_LATENCY_TIMER_MS)


def _unstuff(payload: bytes) -> bytes:
    return payload.replace(b"\xff\xff\xfd\xfd", b"\xff\xff\xfd")


def _stuff(payload: bytes) -> bytes:
    return payload.replace(b"\xff\xff\xfd", b"\xff\xff\xfd\xfd")


class FakeDynamixelPort:
    """Servos `{id: model}` answering on a pty; `set_register`/`get_register` access their control tables."""

    def __init__(self, models: dict[int, str]):
        self.tables = {i: bytearray(256) for i in models}
        self.models = dict(models)
        for i, model in models.items():
            self.set_register(i, "Model_Number", MODEL_NUMBER_TABLE[model])
        self.writes: list[tuple[int, str, int]] = []
        self._master, slave = os.openpty()
        tty.setraw(slave)
        self.path = os.ttyname(slave)
        self._slave = slave
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _address(self, servo_id: int, name: str) -> tuple[int, int]:
        return MODEL_CONTROL_TABLE[self.models[servo_id]][name]

    def set_register(self, servo_id: int, name: str, value: int) -> None:
        addr, length = self._address(servo_id, name)
        self.tables[servo_id][addr : addr + length] = (value % (1 << (8 * length))).to_bytes(length, "little")

    def get_register(self, servo_id: int, name: str) -> int:
        addr, length = self._address(servo_id, name)
        return int.from_bytes(self.tables[servo_id][addr : addr + length], "little", signed=True)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        os.close(self._master)
        os.close(self._slave)

    def _status(self, servo_id: int, params: bytes = b"") -> bytes:
        body = _stuff(bytes([STATUS, 0x00]) + params)
        packet = HEADER + bytes([servo_id]) + (len(body) + 2).to_bytes(2, "little") + body
        return packet + _crc(0, list(packet), len(packet)).to_bytes(2, "little")

    def _handle(self, servo_id: int, inst: int, params: bytes) -> bytes:
        targets = list(self.tables) if servo_id == BROADCAST_ID else [servo_id]
        if inst == PING:
            out = b""
            for i in targets:
                if i in self.tables:
                    out += self._status(i, self.tables[i][0:2] + bytes([52]))
            return out
        if inst == READ and servo_id in self.tables:
            addr, length = int.from_bytes(params[0:2], "little"), int.from_bytes(params[2:4], "little")
            return self._status(servo_id, bytes(self.tables[servo_id][addr : addr + length]))
        if inst == WRITE and servo_id in self.tables:
            addr = int.from_bytes(params[0:2], "little")
            self.tables[servo_id][addr : addr + len(params) - 2] = params[2:]
            self.writes.append((servo_id, addr, int.from_bytes(params[2:], "little")))
            return self._status(servo_id)
        if inst == SYNC_READ:
            addr, length = int.from_bytes(params[0:2], "little"), int.from_bytes(params[2:4], "little")
            return b"".join(
                self._status(i, bytes(self.tables[i][addr : addr + length])) for i in params[4:] if i in self.tables
            )
        if inst == SYNC_WRITE:
            addr, length = int.from_bytes(params[0:2], "little"), int.from_bytes(params[2:4], "little")
            for k in range(4, len(params), length + 1):
                i = params[k]
                if i in self.tables:
                    self.tables[i][addr : addr + length] = params[k + 1 : k + 1 + length]
            return b""
        return b""

    def _serve(self) -> None:
        buffer = b""
        while not self._stop.is_set():
            ready, _, _ = select.select([self._master], [], [], 0.05)
            if not ready:
                continue
            try:
                buffer += os.read(self._master, 4096)
            except OSError:
                return
            while True:
                start = buffer.find(HEADER)
                if start < 0 or len(buffer) < start + 7:
                    break
                buffer = buffer[start:]
                length = int.from_bytes(buffer[5:7], "little")
                if len(buffer) < 7 + length:
                    break
                packet, buffer = buffer[: 7 + length], buffer[7 + length :]
                if _crc(0, list(packet[:-2]), len(packet) - 2) != int.from_bytes(packet[-2:], "little"):
                    continue
                payload = _unstuff(packet[7:-2])
                reply = self._handle(packet[4], payload[0], payload[1:])
                if reply:
                    os.write(self._master, reply)
