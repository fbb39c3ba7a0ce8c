/*
 * The machine's timing floor without Python or ROS, for bench/bench_cross_process.py.
 *
 * Usage: timer_floor RATE_HZ SECONDS PRIORITY
 * Sleeps to absolute deadlines (clock_nanosleep, CLOCK_MONOTONIC) at RATE_HZ for SECONDS, under
 * SCHED_FIFO PRIORITY when > 0, memory locked, and prints
 * "c_timer <periods longer than 1.5 Ts> <longest period ms>": what a C real-time loop misses
 * on this machine, no node can hold.
 */
#include <stdio.h>
#include <stdlib.h>
#include <sched.h>
#include <sys/mman.h>
#include <time.h>

int main(int argc, char **argv)
{
  if (argc != 4) {
    fprintf(stderr, "usage: %s RATE_HZ SECONDS PRIORITY\n", argv[0]);
    return 2;
  }
  const double rate = atof(argv[1]);
  const double seconds = atof(argv[2]);
  const int priority = atoi(argv[3]);
  if (rate <= 0.0 || seconds <= 0.0) {
    fprintf(stderr, "timer_floor: RATE_HZ and SECONDS must be > 0\n");
    return 2;
  }
  if (priority > 0) {
    struct sched_param param = {.sched_priority = priority};
    if (sched_setscheduler(0, SCHED_FIFO, &param) != 0) {
      perror("timer_floor: SCHED_FIFO");
      return 1;
    }
  }
  mlockall(MCL_CURRENT | MCL_FUTURE);
  const long period_ns = (long)(1e9 / rate);
  const long ticks = (long)(rate * seconds);
  struct timespec deadline, now, last;
  clock_gettime(CLOCK_MONOTONIC, &deadline);
  last = deadline;
  long late = 0;
  long longest_ns = 0;
  for (long k = 0; k < ticks; ++k) {
    deadline.tv_nsec += period_ns;
    while (deadline.tv_nsec >= 1000000000L) {
      deadline.tv_nsec -= 1000000000L;
      ++deadline.tv_sec;
    }
    clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &deadline, NULL);
    clock_gettime(CLOCK_MONOTONIC, &now);
    const long period = (now.tv_sec - last.tv_sec) * 1000000000L + (now.tv_nsec - last.tv_nsec);
    last = now;
    if (period > longest_ns) {
      longest_ns = period;
    }
    if (period > period_ns + period_ns / 2) {
      ++late;
    }
  }
  printf("c_timer %ld %.3f\n", late, longest_ns / 1e6);
  return 0;
}
