"""The LLM parser: the paper's few-shot prompt sent to an OpenAI-compatible chat endpoint.

The answer must be a formula in JSON form whose words are known (the schema's, or else the
lexicon's); an invalid answer is sent back with what was wrong, up to ``attempts`` answers in all,
and then rejected with every attempt's problem. The endpoint, model and key come from arguments or
``PARL_LLM_BASE_URL`` (or ``OPENAI_BASE_URL``), ``PARL_LLM_MODEL`` and ``PARL_LLM_API_KEY`` (or
``OPENAI_API_KEY``). The ``openai`` package (``parl[llm]``) is used when installed; otherwise a
plain ``urllib`` client speaks the same protocol.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import urllib.error
import urllib.request
from typing import Any, Literal

from parl.actions import ActionSchema
from parl.errors import ParlError, UnknownWordError
from parl.language import lexicon as lx
from parl.language.errors import LLMError
from parl.language.formula import Formula, Step, to_json_symbol
from parl.language.goal import actions_for_schema
from parl.language.prompt import messages

DEFAULT_BASE_URL = "https://api.openai.com/v1"
DEFAULT_MODEL = "gpt-4"
_FENCE = re.compile(r"```(?:json)?\s*(.*?)```", re.DOTALL)


def _env(*names: str) -> str | None:
    for name in names:
        if os.environ.get(name):
            return os.environ[name]
    return None


def _json_text(answer: str) -> Any:
    fenced = _FENCE.search(answer)
    text = (fenced.group(1) if fenced else answer).strip()
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        start, end = text.find("["), text.rfind("]")
        if 0 <= start < end:
            try:
                return json.loads(text[start : end + 1])
            except json.JSONDecodeError:
                pass
        raise LLMError(f"the answer is not valid JSON ({exc.msg}): {answer[:200]!r}") from None


class LLMParser:
    """Parses instructions with a chat model; ``parser.parse(sentence) -> Formula``."""

    def __init__(
        self,
        base_url: str | None = None,
        model: str | None = None,
        api_key: str | None = None,
        *,
        schema: ActionSchema | None = None,
        lexicon: lx.Lexicon = lx.DEFAULT,
        attempts: int = 3,
        timeout: float = 60.0,
        client: Literal["auto", "openai", "urllib"] = "auto",
    ) -> None:
        if attempts < 1:
            raise ValueError("attempts must be at least 1")
        self.base_url = (
            base_url or _env("PARL_LLM_BASE_URL", "OPENAI_BASE_URL") or DEFAULT_BASE_URL
        ).rstrip("/")
        self.model = model or _env("PARL_LLM_MODEL") or DEFAULT_MODEL
        self.api_key = api_key or _env("PARL_LLM_API_KEY", "OPENAI_API_KEY")
        self.schema, self.lexicon = schema, lexicon
        self.attempts, self.timeout = attempts, timeout
        if client == "auto":
            client = "openai" if importlib.util.find_spec("openai") else "urllib"
        self.client = client

    # ----- vocabulary -----------------------------------------------------------------------
    def vocabulary(self) -> tuple[list[str], list[str]]:
        """The step names and concept words the answer may use (JSON spelling)."""
        if self.schema is not None:
            verbs = [to_json_symbol(v.name) for v in self.schema.verbs]
            concepts = [to_json_symbol(w) for _, vs in self.schema.categories for w in vs]
        else:
            verbs = sorted(self.lexicon.step_names)
            concepts = [to_json_symbol(c) for c in self.lexicon.kind_of]
        return verbs, concepts

    def _normalise(self, step: Step) -> Step:
        args = tuple(
            tuple(
                to_json_symbol(self.lexicon.concept(w) or "-".join(w.lower().split())) for w in arg
            )
            for arg in step.args
        )
        name = to_json_symbol("_".join(step.name.lower().split()))
        family = next((f for (f, _), n in self.lexicon.verb_names.items() if n == name), None)
        name = self.lexicon.verb_names.get((family, len(args)), name) if family else name
        return Step(name, args)

    def validate(self, answer: str) -> Formula:
        """The formula in a model's answer, checked against the known words; raises otherwise."""
        formula = Formula(tuple(self._normalise(s) for s in Formula.from_json(_json_text(answer))))
        if self.schema is not None:
            return Formula.from_actions(actions_for_schema(formula, self.schema, self.lexicon))
        verbs, concepts = self.vocabulary()
        unknown = [s.name for s in formula if s.name not in verbs]
        unknown += [w for s in formula for a in s.args for w in a if w not in concepts]
        if unknown:
            raise UnknownWordError(list(dict.fromkeys(unknown)), verbs + concepts)
        return formula

    # ----- the endpoint ---------------------------------------------------------------------
    def complete(self, chat: list[dict[str, Any]]) -> str:
        """One chat completion's text."""
        if self.client == "openai":
            return self._complete_openai(chat)
        return self._complete_urllib(chat)

    def _complete_urllib(self, chat: list[dict[str, Any]]) -> str:
        url = f"{self.base_url}/chat/completions"
        body = json.dumps({"model": self.model, "messages": chat, "temperature": 0}).encode()
        headers = {"Content-Type": "application/json"}
        if self.api_key:
            headers["Authorization"] = f"Bearer {self.api_key}"
        request = urllib.request.Request(url, data=body, headers=headers, method="POST")
        try:
            with urllib.request.urlopen(request, timeout=self.timeout) as response:
                data = json.load(response)
        except urllib.error.HTTPError as exc:
            detail = exc.read()[:200].decode(errors="replace")
            raise LLMError(f"{url} answered HTTP {exc.code}: {detail}") from None
        except (urllib.error.URLError, OSError) as exc:
            raise LLMError(f"cannot reach {url}: {getattr(exc, 'reason', exc)}") from None
        except json.JSONDecodeError as exc:
            raise LLMError(f"{url} did not answer with JSON: {exc}") from None
        try:
            return data["choices"][0]["message"]["content"] or ""
        except (KeyError, IndexError, TypeError):
            raise LLMError(
                f"{url} did not answer as a chat completion: {str(data)[:200]}"
            ) from None

    def _complete_openai(self, chat: list[dict[str, Any]]) -> str:
        import openai

        client = openai.OpenAI(
            base_url=self.base_url,
            api_key=self.api_key or "unused",
            timeout=self.timeout,
            max_retries=0,
        )
        try:
            response = client.chat.completions.create(
                model=self.model,
                messages=chat,  # type: ignore[arg-type]
                temperature=0,
            )
        except openai.OpenAIError as exc:
            raise LLMError(f"{self.base_url}: {exc}") from None
        return response.choices[0].message.content or ""

    # ----- parsing --------------------------------------------------------------------------
    def parse(self, sentence: str) -> Formula:
        """The formula of ``sentence``, or :class:`LLMError` after ``attempts`` invalid answers."""
        chat = messages(sentence, *self.vocabulary())
        problems = []
        for attempt in range(1, self.attempts + 1):
            answer = self.complete(chat)
            try:
                return self.validate(answer)
            except ParlError as exc:
                problems.append(f"attempt {attempt}: {exc}")
                chat = [
                    *chat,
                    {"role": "assistant", "content": answer},
                    {
                        "role": "user",
                        "content": f"That answer is invalid: {exc}. Answer again with JSON only,"
                        " using only the allowed names and words.",
                    },
                ]
        raise LLMError(
            f"no valid formula for {sentence!r} after {self.attempts} attempt(s): "
            + "; ".join(problems)
        )


def llm_parse(sentence: str, **options: Any) -> Formula:
    """``LLMParser(**options).parse(sentence)``."""
    return LLMParser(**options).parse(sentence)
