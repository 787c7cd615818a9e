ragruss_add_test(llm_test
  SOURCES llama_test.cpp generate_test.cpp tokenizer_test.cpp conversation_test.cpp lora_test.cpp
          precision_test.cpp
  DEPS ragruss::llm ragruss::checkpoint)
ragruss_add_test(llm_cli_test SOURCES cli_test.cpp DEPS ragruss::llm ragruss::checkpoint)
