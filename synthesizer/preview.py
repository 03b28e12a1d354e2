"""Live preview: a tiny HTTP server (asyncio streams, no extra dependency) showing every live
session's current frame as MJPEG (``multipart/x-mixed-replace``), which any browser's
``<img>`` plays.

Routes: ``/`` the page (it polls ``/sessions.json`` and adds an ``<img>`` per live
session), ``/sessions.json``, ``/stream/<session-id>`` the MJPEG stream, ``/frame/<id>.jpg``
the newest frame once.  A viewer only ever gets the newest frame (a slow one skips);
JPEG encoding runs in the default executor, off the event loop.  Given a ``token`` (the
server does so when the preview listens beyond loopback, `synthesizer.access`), every request
must carry it (HTTP Basic: any user name, the token as the password); given ``tls``, it is HTTPS.
"""

from __future__ import annotations

import asyncio
import json
import logging
from urllib.parse import unquote

import cv2

from .access import BASIC_CHALLENGE, http_authorized
from .preview_hub import PreviewHub

log = logging.getLogger(__name__)
BOUNDARY = "ninebyteframe"

PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><title>ninebyte synthesizer: live sessions</title>
<style>body{font-family:sans-serif;background:#222;color:#eee}figure{display:inline-block;margin:8px}
img{display:block;background:#000}</style></head>
<body><h1>Live sessions</h1><p id="status">none yet</p><div id="sessions"></div>
<script>
const shown = new Map();
async function refresh() {
  try {
    const ids = await (await fetch('/sessions.json', {cache: 'no-store'})).json();
    document.getElementById('status').textContent = ids.length ? ids.length + ' live' : 'none live';
    for (const id of ids) if (!shown.has(id)) {
      const fig = document.createElement('figure');
      const img = document.createElement('img');
      img.src = '/stream/' + encodeURIComponent(id);
      img.className = 'live'; img.dataset.session = id;
      const cap = document.createElement('figcaption'); cap.textContent = id;
      fig.append(img, cap); document.getElementById('sessions').append(fig); shown.set(id, fig);
    }
    for (const [id, fig] of shown) if (!ids.includes(id)) { fig.remove(); shown.delete(id); }
  } catch (e) { document.getElementById('status').textContent = 'server gone'; }
}
refresh(); setInterval(refresh, 1000);
</script></body></html>
"""


class PreviewServer:
    def __init__(self, hub: PreviewHub, host: str = "127.0.0.1", port: int = 0, max_fps: float = 30.0,
                 jpeg_quality: int = 80, token: str | None = None, tls=None):
        self.hub, self.host, self.port = hub, host, port
        self._token, self._tls = token, tls  # what every request must carry (None: nothing); ssl.SSLContext
        self.min_interval = 1.0 / max_fps
        self.jpeg_quality = jpeg_quality
        self._server: asyncio.base_events.Server | None = None
        self._clients: set[asyncio.Task] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._events: set[asyncio.Event] = set()

    async def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self.hub.add_listener(self._on_publish)
        self._server = await asyncio.start_server(self._handle, self.host, self.port, ssl=self._tls)
        self.port = self._server.sockets[0].getsockname()[1]
        log.info("preview on %s://%s:%d/", "https" if self._tls else "http", self.host, self.port)

    def _on_publish(self, session_id: str) -> None:  # called from render threads
        loop = self._loop
        if loop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(self._wake)

    def _wake(self) -> None:
        for event in self._events:
            event.set()

    async def close(self) -> None:
        self.hub.remove_listener(self._on_publish)
        if self._server is not None:
            self._server.close()
        for task in list(self._clients):
            task.cancel()
        await asyncio.gather(*self._clients, return_exceptions=True)
        if self._server is not None:
            await self._server.wait_closed()
            self._server = None

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        self._clients.add(task)  # type: ignore[arg-type]
        try:
            request = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), 10)
            line = request.split(b"\r\n", 1)[0].decode("latin-1").split()
            if not http_authorized(self._token, _header(request, "authorization")):
                await self._reply(writer, 401, "text/plain", b"this preview needs the synthesizer's token\n")
                return
            if len(line) < 2 or line[0] not in ("GET", "HEAD"):
                await self._reply(writer, 405, "text/plain", b"only GET\n")
                return
            path = unquote(line[1].split("?", 1)[0])
            if path in ("/", "/index.html"):
                await self._reply(writer, 200, "text/html; charset=utf-8", PAGE.encode())
            elif path == "/sessions.json":
                await self._reply(writer, 200, "application/json", json.dumps(self.hub.sessions()).encode())
            elif path.startswith("/stream/"):
                await self._stream(writer, path[len("/stream/"):])
            elif path.startswith("/frame/") and path.endswith(".jpg"):
                newest = self.hub.newest(path[len("/frame/"):-4])
                if not newest or newest[1] is None:
                    await self._reply(writer, 404, "text/plain", b"no such live session or no frame yet\n")
                else:
                    await self._reply(writer, 200, "image/jpeg", await self._jpeg(newest[1]))
            else:
                await self._reply(writer, 404, "text/plain", b"not found\n")
        except (asyncio.IncompleteReadError, asyncio.LimitOverrunError, ConnectionError, TimeoutError,
                asyncio.TimeoutError):
            pass
        except asyncio.CancelledError:
            pass
        finally:
            self._clients.discard(task)  # type: ignore[arg-type]
            writer.close()

    async def _reply(self, writer, status: int, content_type: str, body: bytes) -> None:
        reason = {200: "OK", 401: "Unauthorized", 404: "Not Found", 405: "Method Not Allowed"}[status]
        challenge = f"WWW-Authenticate: {BASIC_CHALLENGE}\r\n" if status == 401 else ""
        writer.write(f"HTTP/1.1 {status} {reason}\r\nContent-Type: {content_type}\r\nContent-Length: {len(body)}\r\n"
                     f"{challenge}Cache-Control: no-store\r\nConnection: close\r\n\r\n".encode() + body)
        await writer.drain()

    async def _jpeg(self, image) -> bytes:
        loop = asyncio.get_running_loop()
        ok, buf = await loop.run_in_executor(
            None, lambda: cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality]))
        return buf.tobytes() if ok else b""

    async def _stream(self, writer: asyncio.StreamWriter, session_id: str) -> None:
        if self.hub.newest(session_id) is None:
            await self._reply(writer, 404, "text/plain", b"no such live session\n")
            return
        writer.write(("HTTP/1.1 200 OK\r\nCache-Control: no-store\r\nConnection: close\r\n"
                      f"Content-Type: multipart/x-mixed-replace; boundary={BOUNDARY}\r\n\r\n").encode())
        event = asyncio.Event()
        self._events.add(event)
        sent = -1
        loop = asyncio.get_running_loop()
        try:
            while True:
                newest = self.hub.newest(session_id)
                if newest is None:
                    return  # the session ended
                index, image = newest
                if image is not None and index != sent:
                    t0 = loop.time()
                    data = await self._jpeg(image)
                    writer.write(f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(data)}\r\n\r\n"
                                 .encode() + data + b"\r\n")
                    await writer.drain()
                    sent = index
                    wait = self.min_interval - (loop.time() - t0)
                    if wait > 0:
                        await asyncio.sleep(wait)  # rate cap per viewer, not a test sleep
                    continue
                event.clear()
                try:
                    await asyncio.wait_for(event.wait(), 1.0)
                except (TimeoutError, asyncio.TimeoutError):
                    pass
        finally:
            self._events.discard(event)


def _header(request: bytes, name: str) -> str | None:
    """The value of header ``name`` (lower case) in a raw HTTP request head, or None."""
    for line in request.split(b"\r\n")[1:]:
        key, sep, value = line.partition(b":")
        if sep and key.strip().lower() == name.encode():
            return value.strip().decode("latin-1")
    return None
