"""The LLM parser against a chat-completions server that runs inside the test (127.0.0.1 only)."""

from __future__ import annotations

import importlib.util
import json
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import pytest

from parl.language import Formula, LLMError, LLMParser, Step
from parl.language.domains import kitchen_schema
from parl.language.prompt import PREAMBLE, PROMPT_EXAMPLES

CLIENTS = [
    "urllib",
    pytest.param(
        "openai",
        marks=pytest.mark.skipif(
            importlib.util.find_spec("openai") is None, reason="openai not installed"
        ),
    ),
]

GOOD = '[{"name": "pick_up", "args": [["red", "key"]]}]'


class ChatServer:
    """Answers each chat completion with the next scripted reply; records the requests."""

    def __init__(self) -> None:
        self.replies: list[str] = []
        self.requests: list[dict[str, Any]] = []
        self.headers: list[dict[str, str]] = []
        self.status = 200
        server = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:  # noqa: N802 (http.server's name)
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                server.requests.append(body)
                server.headers.append({k.lower(): v for k, v in self.headers.items()})
                if self.path != "/v1/chat/completions" or server.status != 200:
                    self.send_response(404 if server.status == 200 else server.status)
                    self.end_headers()
                    self.wfile.write(b'{"error": {"message": "nope"}}')
                    return
                reply = server.replies.pop(0) if server.replies else "no more answers"
                payload = {
                    "id": "chatcmpl-test",
                    "object": "chat.completion",
                    "created": 0,
                    "model": body["model"],
                    "choices": [
                        {
                            "index": 0,
                            "message": {"role": "assistant", "content": reply},
                            "finish_reason": "stop",
                        }
                    ],
                    "usage": {"prompt_tokens": 1, "completion_tokens": 1, "total_tokens": 2},
                }
                data = json.dumps(payload).encode()
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            def log_message(self, *args: object) -> None:
                pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        self.thread = threading.Thread(target=self.httpd.serve_forever, args=(0.02,), daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture
def server() -> Iterator[ChatServer]:
    s = ChatServer()
    yield s
    s.close()


def _parser(server: ChatServer, client: str, **kw: Any) -> LLMParser:
    return LLMParser(server.url, "test-model", "sk-test", client=client, timeout=10, **kw)  # type: ignore[arg-type]


@pytest.mark.parametrize("client", CLIENTS)
def test_a_valid_answer_is_accepted(server: ChatServer, client: str) -> None:
    server.replies = [GOOD]
    formula = _parser(server, client).parse("pick up the red key")
    assert formula == Formula((Step.of("pick_up", "red key"),))
    assert len(server.requests) == 1
    request = server.requests[0]
    assert request["model"] == "test-model" and request["temperature"] == 0
    assert server.headers[0]["authorization"] == "Bearer sk-test"
    chat = request["messages"]
    assert chat[0]["role"] == "system" and chat[0]["content"].startswith(PREAMBLE)
    # the paper's examples as few-shot turns, then the sentence
    assert chat[1]["content"] == f"Example: {PROMPT_EXAMPLES[0][0]}\nOutput:"
    assert json.loads(chat[2]["content"]) == PROMPT_EXAMPLES[0][1].to_json()
    assert chat[-1] == {"role": "user", "content": "Example: pick up the red key\nOutput:"}


@pytest.mark.parametrize("client", CLIENTS)
def test_invalid_json_is_retried_with_the_problem(server: ChatServer, client: str) -> None:
    server.replies = ["[{'name': 'pick_up', 'args': [{'red', 'key'}]}]", f"```json\n{GOOD}\n```"]
    formula = _parser(server, client).parse("pick up the red key")
    assert str(formula) == "(pick-up red key)"
    assert len(server.requests) == 2
    retry = server.requests[1]["messages"]
    assert retry[-2]["role"] == "assistant" and "'pick_up'" in retry[-2]["content"]
    assert "not valid JSON" in retry[-1]["content"]


@pytest.mark.parametrize("client", CLIENTS)
def test_invalid_json_every_time_is_rejected(server: ChatServer, client: str) -> None:
    server.replies = ["sure! here it is", "{not json", "[{'name': 'open'}]"]
    with pytest.raises(LLMError) as err:
        _parser(server, client).parse("open the red door")
    message = str(err.value)
    assert "no valid formula for 'open the red door' after 3 attempt(s)" in message
    assert message.count("not valid JSON") == 3
    assert len(server.requests) == 3


@pytest.mark.parametrize("client", CLIENTS)
def test_out_of_vocabulary_answers_are_retried_then_rejected(
    server: ChatServer, client: str
) -> None:
    server.replies = [
        '[{"name": "pick_up", "args": [["crimson", "key"]]}]',
        '[{"name": "fetch", "args": [["red", "key"]]}]',
    ]
    with pytest.raises(LLMError) as err:
        _parser(server, client, attempts=2).parse("pick up the red key")
    message = str(err.value)
    assert "attempt 1: unknown word: 'crimson'" in message
    assert "attempt 2: unknown word: 'fetch'" in message
    assert len(server.requests) == 2
    assert "'crimson'" in server.requests[1]["messages"][-1]["content"]


@pytest.mark.parametrize("client", CLIENTS)
def test_answers_fit_the_schema(server: ChatServer, client: str) -> None:
    # the paper's naming (pick_up with a location) and surface words become kitchen tokens
    server.replies = [
        '[{"name": "pick_up", "args": [["red", "plate"], ["sink"]]}]',  # plate: not a kitchen word
        '[{"name": "pick_up", "args": [["Medicine Bottle", "red"], ["top shelf"]]},'
        ' {"name": "place", "args": [["red", "medicine_bottle"], ["sink"]]}]',
    ]
    parser = _parser(server, client, schema=kitchen_schema())
    formula = parser.parse("take the red medicine bottle off the shelf and put it in the sink")
    assert str(formula) == "(pick medicine-bottle red top-shelf) (place red medicine-bottle sink)"
    assert formula.to_actions()[0] in kitchen_schema().actions
    assert "unknown word: 'plate'" in server.requests[1]["messages"][-1]["content"]
    system = server.requests[0]["messages"][0]["content"]
    assert "pick, place" in system and "medicine_bottle" in system and "top_shelf" in system


@pytest.mark.parametrize("client", CLIENTS)
def test_http_errors_are_clear(server: ChatServer, client: str) -> None:
    server.status = 500
    with pytest.raises(LLMError, match="500"):
        _parser(server, client).parse("pick up the red key")
    assert len(server.requests) == 1  # a failing endpoint is not an invalid answer


def test_an_unreachable_endpoint_is_a_clear_error() -> None:
    s = ChatServer()
    url = s.url
    s.close()
    with pytest.raises(LLMError, match="cannot reach"):
        LLMParser(url, client="urllib", timeout=5).parse("pick up the red key")


def test_endpoint_model_and_key_come_from_the_environment(
    server: ChatServer, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("PARL_LLM_BASE_URL", server.url)
    monkeypatch.setenv("PARL_LLM_MODEL", "env-model")
    monkeypatch.setenv("PARL_LLM_API_KEY", "sk-env")
    server.replies = [GOOD]
    assert str(LLMParser(client="urllib").parse("pick up the red key")) == "(pick-up red key)"
    assert server.requests[0]["model"] == "env-model"
    assert server.headers[0]["authorization"] == "Bearer sk-env"


def test_attempts_must_be_positive() -> None:
    with pytest.raises(ValueError, match="attempts"):
        LLMParser("http://127.0.0.1:9", attempts=0)


def test_auto_client_uses_openai_only_when_installed() -> None:
    expected = "openai" if importlib.util.find_spec("openai") else "urllib"
    assert LLMParser("http://127.0.0.1:9").client == expected
