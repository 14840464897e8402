"""What any sequence method can build on: the backbones (``backbones.py``: scratch GPT-2 from a config, any
pre-trained causal LM from the hub, a folder or a GGUF file, truncated, randomly re-initialised as a control) and
LoRA on GPT-2's fused attention (``lora.py``; peft for Llama/Qwen). A method's own networks, heads and losses are
in its package (``lpdt/methods/<family>/``)."""
