#!/usr/bin/env python3
"""Generate a tiny Qwen2-architecture GGUF that makes llama-server emit real tool calls.

"Real server, fake brain": the real Qwen2 tokenizer (from llama.cpp's ggml-vocab-qwen2.gguf) and a
real Qwen chat template, with seeded random weights (N(0, 0.02), seed 0) and a hand-set steer:

- every weight is tiny, so the residual stream is roughly the current token's embedding;
- embedding signal dims: "\\n" -> d0, </tool_call> -> d1, <tool_call> -> d2;
- output.weight: <tool_call>[d0] = 5, <|im_end|>[d1] = 5, "\\n"[d2] = 5, so after
  "assistant\\n" the model opens "<tool_call>\\n" (llama-server's trigger for its tool-call
  grammar) and after "</tool_call>" it ends the turn;
- output.bias on JSON punctuation lets it beat the whitespace the grammar also allows, and a
  small bias on "P" and "z" makes it choose PickPlace and a zone where the grammar offers them.

The grammar then constrains the arguments to the tool's JSON Schema. The values are arbitrary:
tests assert protocol and schema validity, never meaning. Deterministic: same inputs, same bytes.

Usage: make_fixture.py --vocab ggml-vocab-qwen2.gguf --template Qwen-Qwen2.5-7B-Instruct.jinja --out model.gguf
       [--no-steer]   (random weights only: the model never opens a tool call)
"""

import argparse

import numpy as np
import gguf

# Qwen2.5 / Qwen3 added tokens that the vocab-only file leaves as [PADn].
ADDED = {
    151646: ("<|object_ref_start|>", 3), 151647: ("<|object_ref_end|>", 3),
    151648: ("<|box_start|>", 3), 151649: ("<|box_end|>", 3),
    151650: ("<|quad_start|>", 3), 151651: ("<|quad_end|>", 3),
    151652: ("<|vision_start|>", 3), 151653: ("<|vision_end|>", 3),
    151654: ("<|vision_pad|>", 3), 151655: ("<|image_pad|>", 3), 151656: ("<|video_pad|>", 3),
    151657: ("<tool_call>", 4), 151658: ("</tool_call>", 4),
    151659: ("<|fim_prefix|>", 4), 151660: ("<|fim_middle|>", 4),
    151661: ("<|fim_suffix|>", 4), 151662: ("<|fim_pad|>", 4),
    151663: ("<|repo_name|>", 4), 151664: ("<|file_sep|>", 4),
    151665: ("<tool_response>", 4), 151666: ("</tool_response>", 4),
    151667: ("<think>", 4), 151668: ("</think>", 4),
}
NEWLINE, TOOL_CALL, TOOL_CALL_END, IM_END, ENDOFTEXT = 198, 151657, 151658, 151645, 151643
N_EMBD, N_LAYER, N_HEAD, N_HEAD_KV, N_FF, N_CTX = 64, 2, 4, 2, 128, 4096


def ascii_id(c: str) -> int:
    # Qwen's byte-level BPE puts the printable ASCII characters from "!" at ids 0..93.
    return ord(c) - 33


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--vocab", required=True)
    ap.add_argument("--template", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--no-steer", action="store_true")
    a = ap.parse_args()

    reader = gguf.GGUFReader(a.vocab)
    tokens = list(reader.fields["tokenizer.ggml.tokens"].contents())
    types = list(reader.fields["tokenizer.ggml.token_type"].contents())
    merges = list(reader.fields["tokenizer.ggml.merges"].contents())
    for i, (text, kind) in ADDED.items():
        tokens[i], types[i] = text, kind
    n_vocab = len(tokens)
    with open(a.template, encoding="utf-8") as f:
        template = f.read()

    w = gguf.GGUFWriter(a.out, "qwen2")
    w.add_name("ace-tiny-qwen2-tools")
    w.add_context_length(N_CTX)
    w.add_embedding_length(N_EMBD)
    w.add_block_count(N_LAYER)
    w.add_feed_forward_length(N_FF)
    w.add_head_count(N_HEAD)
    w.add_head_count_kv(N_HEAD_KV)
    w.add_rope_freq_base(1e6)
    w.add_layer_norm_rms_eps(1e-6)
    w.add_file_type(gguf.LlamaFileType.MOSTLY_F16)
    w.add_tokenizer_model("gpt2")
    w.add_tokenizer_pre("qwen2")
    w.add_token_list(tokens)
    w.add_token_types(types)
    w.add_token_merges(merges)
    w.add_eos_token_id(IM_END)
    w.add_bos_token_id(ENDOFTEXT)
    w.add_pad_token_id(ENDOFTEXT)
    w.add_add_bos_token(False)
    w.add_chat_template(template)

    rng = np.random.default_rng(0)

    def normal(*shape):
        return (rng.standard_normal(shape) * 0.02).astype(np.float32)

    head_dim = N_EMBD // N_HEAD
    kv = head_dim * N_HEAD_KV
    embd = normal(n_vocab, N_EMBD)
    out = normal(n_vocab, N_EMBD)
    bias = np.zeros(n_vocab, dtype=np.float32)
    if not a.no_steer:
        embd[NEWLINE, 0] = 1.0
        embd[TOOL_CALL_END, 1] = 1.0
        embd[TOOL_CALL, 2] = 1.0
        out[TOOL_CALL, 0] = 5.0
        out[IM_END, 1] = 5.0
        out[NEWLINE, 2] = 5.0
        for c, b in {'"': 3.0, "}": 2.8, ",": 2.6, "{": 2.5, ":": 2.5}.items():
            bias[ascii_id(c)] = b
        bias[TOOL_CALL_END] = 2.0
        # Where the grammar offers both tool names, "P" (PickPlace) beats "M" (MaskInterface);
        # where it offers the place forms, "z" (zone) wins, so the call is never "onto itself".
        bias[ascii_id("P")] = 1.0
        bias[ascii_id("z")] = 1.0

    w.add_tensor("token_embd.weight", embd.astype(np.float16))
    for i in range(N_LAYER):
        p = f"blk.{i}."
        w.add_tensor(p + "attn_norm.weight", np.ones(N_EMBD, dtype=np.float32))
        w.add_tensor(p + "attn_q.weight", normal(N_EMBD, N_EMBD))
        w.add_tensor(p + "attn_q.bias", np.zeros(N_EMBD, dtype=np.float32))
        w.add_tensor(p + "attn_k.weight", normal(kv, N_EMBD))
        w.add_tensor(p + "attn_k.bias", np.zeros(kv, dtype=np.float32))
        w.add_tensor(p + "attn_v.weight", normal(kv, N_EMBD))
        w.add_tensor(p + "attn_v.bias", np.zeros(kv, dtype=np.float32))
        w.add_tensor(p + "attn_output.weight", normal(N_EMBD, N_EMBD))
        w.add_tensor(p + "ffn_norm.weight", np.ones(N_EMBD, dtype=np.float32))
        w.add_tensor(p + "ffn_gate.weight", normal(N_FF, N_EMBD))
        w.add_tensor(p + "ffn_up.weight", normal(N_FF, N_EMBD))
        w.add_tensor(p + "ffn_down.weight", normal(N_EMBD, N_FF))
    w.add_tensor("output_norm.weight", np.ones(N_EMBD, dtype=np.float32))
    w.add_tensor("output.weight", out.astype(np.float16))
    w.add_tensor("output.bias", bias)

    w.write_header_to_file()
    w.write_kv_data_to_file()
    w.write_tensors_to_file()
    w.close()


if __name__ == "__main__":
    main()
