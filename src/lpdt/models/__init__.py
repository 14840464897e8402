"""Token embeddings, backbones (scratch / pre-trained LM + LoRA), heads and prompt regularisers."""
