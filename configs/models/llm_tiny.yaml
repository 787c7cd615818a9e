# The embedded default's small LLaMA (same code paths as Vicuna-7B; ragruss::llm::LlamaConfig keys,
# which are the Hugging Face config.json keys). vocab_size matches the SentencePiece vocabulary
# trained on the dataset text (ragruss::llm::TokenizerTrainOptions.vocab_size).
vocab_size: 1000
hidden_size: 256
intermediate_size: 688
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
