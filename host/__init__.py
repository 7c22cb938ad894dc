"""The host process (the paper's industrial computer): camera, classifier, job over the bus, records."""
