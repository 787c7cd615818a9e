# The embedded default's small LLaMA (same code paths as Vicuna-7B; ragruss::llm::LlamaConfig keys,
# which are the Hugging Face config.json keys). pretrain-lm replaces vocab_size by the size of the
# SentencePiece vocabulary it trains on the dataset text. Width 128 / 4 layers (about 1 M parameters):
# a dataset-C prompt with two contexts is ~500 positions (6 frames x 49 visual tokens), so the
# fine-tuning budget on 2 CPU cores, not the text, sets the size.
vocab_size: 1000
hidden_size: 128
intermediate_size: 344
num_hidden_layers: 4
num_attention_heads: 4
num_key_value_heads: 4
rms_norm_eps: 1.0e-6
rope_theta: 10000.0
max_position_embeddings: 1024
hidden_act: silu
tie_word_embeddings: false
bos_token_id: 1
eos_token_id: 2
pad_token_id: 0
