"""A real OpenAI-compatible chat-completions server on 127.0.0.1, for tests of the live path.

It answers ``POST /v1/chat/completions`` (and ``/chat/completions``) with canned text, counts
requests, keeps their bodies and Authorization headers, and can be scripted to fail: each
entry of ``script`` is consumed by one request and is either an HTTP status to return (429,
500), ``"malformed"`` (a 200 whose body is not JSON), ``"html"`` (a 200 carrying a web page,
as a wrong api_base gives), or ``"ok"``. ``delay_s`` holds every answer back (a hanging
server, with a delay past the client's timeout).
"""

from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


class FakeOpenAI:
    """The server, its request log and its failure script."""

    def __init__(self, answer: str = "Here is the reward.\n```python\ndef f():\n    return 1\n```"):
        self.answer = answer
        self.requests: list[dict] = []
        self.authorizations: list[str | None] = []  # each request's Authorization header
        self.script: list[object] = []
        self.delay_s = 0.0  # per answer, to make concurrent callers overlap
        self.finish_reason = "stop"  # "length": every answer says it was cut off
        self._lock = threading.Lock()
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args) -> None:  # keep test output quiet
                pass

            def do_POST(self) -> None:
                length = int(self.headers.get("Content-Length", 0))
                body = json.loads(self.rfile.read(length) or b"{}")
                with server._lock:
                    server.requests.append(body)
                    server.authorizations.append(self.headers.get("Authorization"))
                    step = server.script.pop(0) if server.script else "ok"
                if server.delay_s:
                    import time

                    time.sleep(server.delay_s)
                if isinstance(step, int):
                    self._send(step, {"error": {"message": f"scripted {step}",
                                                "type": "server_error", "code": step}})
                elif step == "malformed":
                    self._send(200, None, raw=b"{not json")
                elif step == "html":
                    self._send(200, None, raw=b"<html><body>Welcome</body></html>",
                               content_type="text/html")
                else:
                    self._send(200, server.completion(body))

            def _send(self, status: int, payload, raw: bytes | None = None,
                      content_type: str = "application/json") -> None:
                data = raw if raw is not None else json.dumps(payload).encode()
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", content_type)
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up waiting (a test of its timeout)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.port = self.httpd.server_address[1]
        self.base_url = f"http://127.0.0.1:{self.port}/v1"
        self._thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    def completion(self, body: dict) -> dict:
        """Returns an OpenAI-shaped chat completion carrying the canned answer."""
        return {
            "id": f"chatcmpl-{len(self.requests)}", "object": "chat.completion",
            "created": 1_700_000_000, "model": f"served-{body.get('model', '?')}",
            "choices": [{"index": 0, "finish_reason": self.finish_reason,
                         "message": {"role": "assistant", "content": self.answer}}],
            "usage": {"prompt_tokens": 11, "completion_tokens": 7, "total_tokens": 18},
        }

    def start(self) -> FakeOpenAI:
        self._thread.start()
        return self

    def stop(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
