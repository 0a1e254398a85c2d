"""Tiny randomly initialised text encoders with word-level tokenizers, built offline (no hub) for the tests."""

from pathlib import Path

import torch

INSTRUCTION_WORDS = (
    "push move slide put the to towards close next of red blue green yellow moon cube star pentagon block "
    "left right top bottom center board corner side purple pole apart from away separate"
).split()


def save_word_tokenizer(folder: Path, pad: str, unk: str, **special_tokens) -> int:
    """A whitespace word-level tokenizer over INSTRUCTION_WORDS. Returns the vocabulary size."""
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    vocab = {token: index for index, token in enumerate([pad, unk, *special_tokens.values(), *INSTRUCTION_WORDS])}
    backend = Tokenizer(models.WordLevel(vocab, unk_token=unk))
    backend.pre_tokenizer = pre_tokenizers.Whitespace()
    tokenizer = PreTrainedTokenizerFast(
        tokenizer_object=backend, pad_token=pad, unk_token=unk, model_max_length=32, **special_tokens
    )
    tokenizer.save_pretrained(folder)
    return len(vocab)


def save_tiny_t5(folder: Path) -> str:
    """A 16-wide, 2-layer T5 encoder."""
    from transformers import T5Config, T5EncoderModel

    vocab_size = save_word_tokenizer(folder, pad="<pad>", unk="<unk>", eos_token="</s>")
    torch.manual_seed(0)
    config = T5Config(
        vocab_size=vocab_size, d_model=16, d_kv=8, d_ff=32, num_layers=2, num_heads=2,
        pad_token_id=0, eos_token_id=2, decoder_start_token_id=0,
    )  # fmt: skip
    T5EncoderModel(config).save_pretrained(folder)
    return str(folder)


def save_tiny_bert(folder: Path) -> str:
    """A 12-wide, 1-layer BERT: the AutoModel path of the text encoder."""
    from transformers import BertConfig, BertModel

    vocab_size = save_word_tokenizer(folder, pad="[PAD]", unk="[UNK]", cls_token="[CLS]", sep_token="[SEP]")
    torch.manual_seed(0)
    config = BertConfig(
        vocab_size=vocab_size, hidden_size=12, num_hidden_layers=1, num_attention_heads=2, intermediate_size=24,
        pad_token_id=0,
    )  # fmt: skip
    BertModel(config).save_pretrained(folder)
    return str(folder)
