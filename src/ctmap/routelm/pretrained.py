"""Fine-tuning a local pretrained checkpoint with LoRA: what the ``base_model`` path of training reads.

Loading the checkpoint and its tokenizer from disk (:func:`_load_base`; nothing is downloaded),
the prompt text of a chat record (:func:`chat_prompt_text`: the model's chat template, else plain
role lines; decoding writes the same), the encoded training pairs (:func:`_hf_encoder`) and the
LoRA adapters (:func:`_lora`). transformers and peft are imported lazily.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import InvalidInput


def _load_base(base_model):
    """Load a local pretrained causal LM and its tokenizer; InvalidInput when no weights are on disk."""
    p = Path(base_model)
    weights = list(p.glob("*.safetensors")) + list(p.glob("*.bin")) + list(p.glob("*.safetensors.index.json"))
    if not p.is_dir() or not (p / "config.json").is_file() or not weights:
        raise InvalidInput(f"--base-model {base_model}: no pretrained checkpoint there (need config.json and "
                           "*.safetensors / *.bin weights on disk; nothing is downloaded)")
    from transformers import AutoModelForCausalLM, AutoTokenizer

    try:
        tok = AutoTokenizer.from_pretrained(str(p), local_files_only=True)
        model = AutoModelForCausalLM.from_pretrained(str(p), local_files_only=True)
    except (OSError, ValueError) as e:
        raise InvalidInput(f"--base-model {base_model}: cannot load it: {e}") from e
    if tok.pad_token_id is None:
        tok.pad_token = tok.eos_token
    return model, tok


def chat_prompt_text(hf_tok, messages: list[dict], system: bool = True) -> str:
    """Prompt text for a pretrained model: its chat template when it has one, else plain role lines."""
    msgs = [m for m in messages if m.get("role") == "user" or (system and m.get("role") == "system")]
    if getattr(hf_tok, "chat_template", None):
        return hf_tok.apply_chat_template(msgs, tokenize=False, add_generation_prompt=True)
    return "".join(f"{m['role'].capitalize()}: {m['content']}\n" for m in msgs) + "Assistant: "


def _hf_encoder(hf_tok, records: list[dict]):
    seqs = []
    for r in records:
        prompt = hf_tok(chat_prompt_text(hf_tok, r["messages"]), add_special_tokens=False)["input_ids"]
        ans = next(m["content"] for m in r["messages"] if m.get("role") == "assistant")
        ids = prompt + hf_tok(ans, add_special_tokens=False)["input_ids"] + [hf_tok.eos_token_id]
        seqs.append((ids, len(prompt)))
    return seqs


def _lora(model):
    from peft import LoraConfig, get_peft_model

    try:
        return get_peft_model(model, LoraConfig(r=8, lora_alpha=16, lora_dropout=0.05, task_type="CAUSAL_LM"))
    except ValueError:  # architecture unknown to peft: adapt every linear layer
        return get_peft_model(model, LoraConfig(r=8, lora_alpha=16, lora_dropout=0.05, task_type="CAUSAL_LM",
                                                target_modules="all-linear"))
