"""Policy configs the tests share (tests/ is on sys.path through the root conftest)."""

from uqvla.policies.default import DefaultPolicyConfig

# The served test ensemble: both cameras at 16x16, language, state; compute in milliseconds.
TINY = DefaultPolicyConfig(
    chunk_len=4,
    image_size=(16, 16),
    cnn_channels=(8, 8),
    context_dim=16,
    hidden_dim=32,
    num_blocks=1,
    time_embed_dim=16,
    vocab_size=256,
)

# Small but complete: both cameras, language, state, object features, padded action dims.
COMPLETE = DefaultPolicyConfig(
    chunk_len=10,
    action_dim=7,
    model_action_dim=9,
    image_size=(32, 32),
    feature_dim=4,
    cnn_channels=(8, 16),
    hidden_dim=64,
    context_dim=32,
)
