"""The default policy: a small multimodal flow-matching VLA for this project's scale."""

from uqvla.policies.default.checkpoint import load_member, save_member
from uqvla.policies.default.config import KIND, DefaultPolicyConfig
from uqvla.policies.default.model import DefaultContext, DefaultPolicy
from uqvla.policies.default.tokenizer import tokenize

__all__ = [
    "KIND",
    "DefaultContext",
    "DefaultPolicy",
    "DefaultPolicyConfig",
    "load_member",
    "save_member",
    "tokenize",
]
