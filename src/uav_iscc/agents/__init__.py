"""Action distributions and neural networks shared by the trainers."""
