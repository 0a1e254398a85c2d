"""Shared fixtures: tiny models built offline (no hub), small enough for 2 CPU cores."""

import os

import pytest
import torch

os.environ.setdefault("HF_HUB_OFFLINE", "1")
torch.set_num_threads(2)

INSTRUCTION_WORDS = (
    "push move slide put the to towards close next of red blue green yellow moon cube star pentagon block "
    "left right top bottom center board corner side purple pole apart from away separate"
).split()


def save_word_tokenizer(folder, pad: str, unk: str, words=INSTRUCTION_WORDS, **special_tokens) -> int:
    """A whitespace word-level tokenizer over `words`, built without any download. Returns the vocabulary size."""
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    vocab = {token: index for index, token in enumerate([pad, unk, *special_tokens.values(), *words])}
    backend = Tokenizer(models.WordLevel(vocab, unk_token=unk))
    backend.pre_tokenizer = pre_tokenizers.Whitespace()
    tokenizer = PreTrainedTokenizerFast(
        tokenizer_object=backend, pad_token=pad, unk_token=unk, model_max_length=32, **special_tokens
    )
    tokenizer.save_pretrained(folder)
    return len(vocab)


@pytest.fixture(scope="session")
def tiny_t5(tmp_path_factory) -> str:
    """A randomly initialised 16-wide T5 encoder with its tokenizer, saved to a folder (the text encoder by path)."""
    from transformers import T5Config, T5EncoderModel

    folder = tmp_path_factory.mktemp("tiny_t5")
    vocab_size = save_word_tokenizer(folder, pad="<pad>", unk="<unk>", eos_token="</s>")
    torch.manual_seed(0)
    config = T5Config(
        vocab_size=vocab_size, d_model=16, d_kv=8, d_ff=32, num_layers=2, num_heads=2,
        pad_token_id=0, eos_token_id=2, decoder_start_token_id=0,
    )  # fmt: skip
    T5EncoderModel(config).save_pretrained(folder)
    return str(folder)
