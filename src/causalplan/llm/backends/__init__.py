"""LLM backends: embedded llama.cpp (default), OpenAI-compatible HTTP, scripted/replay."""
