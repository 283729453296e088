"""Plans: what a campaign file and a population file ask for, validated before anything runs."""
