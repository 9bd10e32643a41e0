// scheduler.js: "one request in flight, the newest state next", the page's one request scheduler. The 3D
// view and each slice panel own one.
//
// The scheduler pulls rather than queues: whenever it is free it asks its owner `take()` for the request
// that would bring the screen up to date (null when what is shown is current). States that came and went
// while a request ran were never sent: they are dropped, not queued, so a view follows the mouse without a
// backlog on a slow renderer.
// * `pump()` after every change: sends at once when nothing is in flight, else when the request returns.
// * `abort()` cancels the request in flight (its answer, if it comes, is dropped) when it went stale.
// * A 503 (the service's queue is full) is retried after BUSY_RETRY_MS with the newest state; any other
//   failure goes to `failed(job, err)`, whose owner decides whether `take()` asks again.

import { isAbort } from "./api.js";

export const BUSY_RETRY_MS = 1000;

export class LatestScheduler {
  /**
   * take(): null, or a job {run(signal) -> Promise<result>, ...anything the owner wants back};
   * done(job, result) when its answer arrives and no abort came; failed(job, err) for errors other than
   * aborts and 503s; busy(job, err) for a 503 (optional: a message while it waits); activity(busy) when the
   * in-flight state changes (optional: a busy indicator).
   */
  constructor({ take, done, failed, busy = () => {}, activity = () => {} }) {
    Object.assign(this, { take, done, failed, busy, activity });
    this.inflight = null; // {job, controller}
    this.retryAt = 0;
    this.retryTimer = null;
  }

  /** The job in flight, or null. */
  get current() {
    return this.inflight?.job ?? null;
  }

  pump() {
    if (this.inflight || performance.now() < this.retryAt) return;
    const job = this.take();
    if (!job) return;
    const controller = new AbortController();
    const mine = { job, controller };
    this.inflight = mine;
    this.activity(true);
    job
      .run(controller.signal)
      .then((result) => {
        if (this.inflight !== mine) return; // aborted meanwhile
        this.inflight = null;
        this.done(job, result);
      })
      .catch((err) => {
        if (this.inflight === mine) this.inflight = null;
        if (isAbort(err) || controller.signal.aborted) return;
        if (err?.status === 503) {
          this.retryAt = performance.now() + BUSY_RETRY_MS;
          clearTimeout(this.retryTimer);
          this.retryTimer = setTimeout(() => this.pump(), BUSY_RETRY_MS);
          this.busy(job, err);
          return;
        }
        this.failed(job, err);
      })
      .finally(() => {
        if (!this.inflight) this.activity(false);
        this.pump();
      });
  }

  /** Cancel the request in flight; the next pump() sends the newest state. */
  abort() {
    if (!this.inflight) return;
    this.inflight.controller.abort();
    this.inflight = null;
    this.activity(false);
  }
}
