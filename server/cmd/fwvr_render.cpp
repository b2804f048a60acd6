// Placeholder while the engine is assembled; replaced by the real tool.
#include <cstdio>
int main() { std::fprintf(stderr, "fwvr-render: not built yet\n"); return 2; }
