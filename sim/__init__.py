"""The plant simulator: plants, stick-slip integration, the sampled loop, excitation."""
