# One message of the reasoning chain: a prompt, a reply, a tool call or its result.
string stage
# system | user | assistant | tool | note
string role
string text
string tool_name
string arguments
bool ok
float64 duration
uint32 prompt_tokens
uint32 completion_tokens
