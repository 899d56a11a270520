"""A local HTTP server that speaks the parts of the OpenAI protocol CTMap uses.

Real HTTP on 127.0.0.1 (an ephemeral port), so the official ``openai`` client is exercised end to end:
``POST /v1/chat/completions``, ``POST /v1/files`` (multipart upload), ``POST /v1/fine_tuning/jobs``,
``GET /v1/fine_tuning/jobs/{id}`` (each poll advances the job: validating_files -> running ->
succeeded), ``GET /v1/fine_tuning/jobs/{id}/events``.

Tests script the chat answers with ``server.chat = callable(body) -> reply`` where a reply is a
string (assistant text), ``{"tool": name, "arguments": {...}}`` (a tool call), or
``(status, json_body)`` (an HTTP error). Every request body is logged in ``server.log``.
"""

from __future__ import annotations

import email
import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


class FakeOpenAI:
    """Start with ``with FakeOpenAI() as srv: ... srv.base_url ...``."""

    def __init__(self, *, fail_job: bool = False, polls_to_finish: int = 2):
        self.chat = lambda body: "Route (x, y): (0, 0)"
        self.log: list[tuple[str, str, object]] = []
        self.files: dict[str, dict] = {}
        self.jobs: dict[str, dict] = {}
        self.fail_job = fail_job
        self.polls_to_finish = polls_to_finish
        self._n = 0
        self._server = ThreadingHTTPServer(("127.0.0.1", 0), self._handler())
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self._server.server_address[1]}/v1"

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._server.shutdown()
        self._server.server_close()

    def _id(self, prefix: str) -> str:
        self._n += 1
        return f"{prefix}-{self._n:04d}"

    # ------------------------------------------------------------------ protocol
    def chat_completion(self, body: dict):
        reply = self.chat(body)
        if isinstance(reply, tuple):
            return reply
        msg: dict = {"role": "assistant", "content": None}
        finish = "stop"
        if isinstance(reply, dict) and "tool" in reply:
            args = reply["arguments"]
            msg["tool_calls"] = [{"id": self._id("call"), "type": "function",
                                  "function": {"name": reply["tool"],
                                               "arguments": args if isinstance(args, str) else json.dumps(args)}}]
            finish = "tool_calls"
        else:
            msg["content"] = str(reply)
        return 200, {"id": self._id("chatcmpl"), "object": "chat.completion", "created": int(time.time()),
                     "model": body.get("model", ""), "choices": [{"index": 0, "message": msg, "finish_reason": finish,
                                                                  "logprobs": None}],
                     "usage": {"prompt_tokens": 10, "completion_tokens": 10, "total_tokens": 20}}

    def upload(self, content_type: str, raw: bytes):
        msg = email.message_from_bytes(b"Content-Type: " + content_type.encode() + b"\r\n\r\n" + raw)
        fields, data, filename = {}, b"", "upload"
        for part in msg.get_payload():
            name = part.get_param("name", header="content-disposition")
            if part.get_filename():
                filename = part.get_filename()
                data = part.get_payload(decode=True)
            else:
                fields[name] = part.get_payload(decode=True).decode()
        fid = self._id("file")
        self.files[fid] = {"id": fid, "object": "file", "bytes": len(data), "created_at": int(time.time()),
                           "filename": filename, "purpose": fields.get("purpose", ""), "status": "processed",
                           "content": data}
        return 200, {k: v for k, v in self.files[fid].items() if k != "content"}

    def create_job(self, body: dict):
        if body.get("training_file") not in self.files:
            return 400, {"error": {"message": "training_file not found", "type": "invalid_request_error"}}
        jid = self._id("ftjob")
        self.jobs[jid] = {"id": jid, "object": "fine_tuning.job", "created_at": int(time.time()), "error": None,
                          "fine_tuned_model": None, "finished_at": None,
                          "hyperparameters": (body.get("method") or {}).get("supervised", {}).get("hyperparameters")
                          or body.get("hyperparameters") or {},
                          "model": body["model"], "organization_id": "org-fake", "result_files": [],
                          "seed": body.get("seed") or 0, "status": "validating_files", "trained_tokens": None,
                          "training_file": body["training_file"], "validation_file": None, "_polls": 0,
                          "_events": [("info", "Validating training file")]}
        return 200, self._public(self.jobs[jid])

    def get_job(self, jid: str):
        job = self.jobs.get(jid)
        if job is None:
            return 404, {"error": {"message": f"job {jid} not found", "type": "invalid_request_error"}}
        job["_polls"] += 1
        if job["status"] == "validating_files":
            job["status"] = "running"
            job["_events"].append(("info", "Fine-tuning job started"))
        elif job["status"] == "running" and job["_polls"] >= self.polls_to_finish:
            job["finished_at"] = int(time.time())
            if self.fail_job:
                job["status"] = "failed"
                job["error"] = {"code": "invalid_training_file", "message": "bad file", "param": None}
                job["_events"].append(("error", "Job failed"))
            else:
                job["status"] = "succeeded"
                job["fine_tuned_model"] = f"ft:{job['model']}:ctmap::{jid[-4:]}"
                job["trained_tokens"] = 1234
                job["_events"].append(("info", "The job has successfully completed"))
        return 200, self._public(job)

    def job_events(self, jid: str):
        job = self.jobs.get(jid)
        if job is None:
            return 404, {"error": {"message": f"job {jid} not found"}}
        data = [{"id": f"ftevent-{i}", "object": "fine_tuning.job.event", "created_at": job["created_at"] + i,
                 "level": lvl, "message": m, "type": "message"} for i, (lvl, m) in enumerate(job["_events"])]
        return 200, {"object": "list", "data": data[::-1], "has_more": False}

    @staticmethod
    def _public(job: dict) -> dict:
        return {k: v for k, v in job.items() if not k.startswith("_")}

    # ------------------------------------------------------------------ HTTP
    def _handler(self):
        fake = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *a):  # quiet
                pass

            def _send(self, status, body):
                raw = json.dumps(body).encode()
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(raw)))
                self.end_headers()
                self.wfile.write(raw)

            def do_POST(self):
                raw = self.rfile.read(int(self.headers.get("Content-Length", 0)))
                path = self.path.split("?")[0]
                if path.endswith("/files"):
                    fake.log.append(("POST", path, None))
                    return self._send(*fake.upload(self.headers["Content-Type"], raw))
                body = json.loads(raw or b"{}")
                fake.log.append(("POST", path, body))
                if path.endswith("/chat/completions"):
                    return self._send(*fake.chat_completion(body))
                if path.endswith("/fine_tuning/jobs"):
                    return self._send(*fake.create_job(body))
                self._send(404, {"error": {"message": f"no route {path}"}})

            def do_GET(self):
                path = self.path.split("?")[0]
                fake.log.append(("GET", path, None))
                parts = path.strip("/").split("/")
                if len(parts) >= 4 and parts[1:3] == ["fine_tuning", "jobs"]:
                    if len(parts) == 5 and parts[4] == "events":
                        return self._send(*fake.job_events(parts[3]))
                    return self._send(*fake.get_job(parts[3]))
                self._send(404, {"error": {"message": f"no route {path}"}})

        return Handler
