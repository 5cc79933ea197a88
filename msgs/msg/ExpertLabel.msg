# In state, the program should choose action.
GameState state
uint8 action
Provenance provenance
