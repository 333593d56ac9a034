"""Plants and emulated boards for software-in-the-loop runs. Never imports the controller."""
