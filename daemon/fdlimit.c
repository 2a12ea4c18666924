/* See fdlimit.h. */
#include "fdlimit.h"

#include <errno.h>
#include <string.h>
#include <sys/resource.h>

#include "log.h"
#include "store/store.h"

unsigned long kx_fdlimit_need(const kx_config *cfg) {
  /* and the replaced files the store holds until their replies are out */
  unsigned long n = (unsigned long)cfg->max_connections + 64 + 4 * (unsigned long)cfg->workers +
                    KX_STORE_HELD_MAX;
  if (cfg->metrics != NULL)
    n += (unsigned long)cfg->metrics_max_connections;
  return n;
}

void kx_fdlimit_fit(const kx_config *cfg) {
  struct rlimit rl;
  if (getrlimit(RLIMIT_NOFILE, &rl) < 0)
    return;
  rlim_t need = (rlim_t)kx_fdlimit_need(cfg);
  if (rl.rlim_cur != RLIM_INFINITY && rl.rlim_cur < need) {
    struct rlimit up = rl;
    up.rlim_cur = rl.rlim_max == RLIM_INFINITY || rl.rlim_max > need ? need : rl.rlim_max;
    if (setrlimit(RLIMIT_NOFILE, &up) == 0)
      rl = up;
    else
      kx_log_warn("open files: cannot raise the limit: %s", strerror(errno));
  }
  if (rl.rlim_cur != RLIM_INFINITY && rl.rlim_cur < need)
    kx_log_warn("open files: the limit is %llu, below the %llu that max-connections (%d), "
                "metrics-max-connections and the workers may hold; raise it (LimitNOFILE=, "
                "ulimit -n) or lower max-connections",
                (unsigned long long)rl.rlim_cur, (unsigned long long)need, cfg->max_connections);
}
