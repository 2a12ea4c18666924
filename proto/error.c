#include "kxp.h"
