#include "cli.h"

int main(int argc, char** argv) { return ragruss::app::main_entry(argc, argv); }
