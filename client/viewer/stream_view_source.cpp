#include "client/viewer/stream_view_source.h"

#include <atomic>
#include <chrono>
#include <cstdio>
#include <map>
#include <mutex>
#include <optional>
#include <random>
#include <set>
#include <thread>

#include "client/reconnecting_client.h"
#include "client/stream_client.h"
#include "common/error.h"
#include "common/wire.h"

namespace fwvr {
namespace {

constexpr std::chrono::milliseconds kPollSlice{5};
// Wait before resending a rate-limited request (the server's bucket refills
// at max_requests_per_second; one slot is 1/rate).
constexpr double kMinResendMs = 50;

// Stages a view will deliver: the approximation plus one per detail level
// listed in its header.
int stage_count(const v1::ViewHeader& h) {
  std::set<uint32_t> levels;
  for (const auto& b : h.bands())
    if (b.kind() != v1::BAND_APPROXIMATION) levels.insert(b.level());
  return 1 + static_cast<int>(levels.size());
}

}  // namespace

struct StreamViewSource::Impl {
  Impl(StreamClientOptions client_options, std::string name, int retries)
      : options(std::move(client_options)), dataset(std::move(name)), rng(std::random_device{}()) {
    policy.attempts = retries + 1;
  }

  const StreamClientOptions options;
  const std::string dataset;
  RetryPolicy policy;
  std::mt19937 rng;
  std::unique_ptr<StreamClient> client;  // owned by `thread` once it runs
  std::thread thread;
  std::atomic<bool> stop{false};
  double resend_ms = kMinResendMs;

  // Guarded by `mutex`: window thread <-> network thread.
  std::mutex mutex;
  uint64_t next_ticket = 1;
  uint64_t newest_ticket = 0;  // last ticket handed out
  uint64_t done_ticket = 0;    // newest ticket known to be finished (or failed)
  uint64_t due_ticket = 0;     // the ticket in flight while StreamClient::next_view_due() holds, else 0
  uint64_t shown_ticket = 0;   // newest ticket of a stage put into the outbox
  std::optional<std::pair<uint64_t, ViewParams>> inbox;
  SourceUpdate outbox;
  std::string failure;  // set once; the link is dead

  // Network thread only.
  uint64_t ticket = 0;     // of the newest view sent
  uint64_t request_id = 0;
  ViewParams sent;
  // What stages are labelled with, by request id: the newest request and
  // the one before it (a pipelined request queues behind the view still
  // arriving, whose stages keep coming under its own id; the stream client
  // ignores frames of anything older).
  struct SentView {
    uint64_t ticket = 0;
    ViewParams params;
    std::optional<v1::ViewHeader> header;
  };
  std::map<uint64_t, SentView> views;
  std::optional<std::chrono::steady_clock::time_point> resend_at;
  int failed_tries = 0;    // since the last view that ended

  // A new connection: hello, then the dataset opened.
  v1::DatasetInfo open_link() {
    client.reset();
    auto c = std::make_unique<StreamClient>(options);
    c->connect();
    v1::DatasetInfo info = c->open_dataset(dataset);
    client = std::move(c);
    return info;
  }

  // After the link failed with `error`: true once a new link is open (the
  // view in flight, if any, to be sent again), false when the link is dead
  // (`failure` set) or the source is stopping.
  bool reconnect(const std::exception& error) {
    client.reset();
    std::string why = error.what();
    bool retry = retryable(error);
    while (retry && failed_tries + 1 < policy.attempts) {
      note("link lost (" + why + "): connecting again, try " + std::to_string(failed_tries + 2) + " of " +
           std::to_string(policy.attempts));
      const auto until = std::chrono::steady_clock::now() +
                         std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                             retry_delay(policy, failed_tries, rng));
      ++failed_tries;
      while (std::chrono::steady_clock::now() < until) {
        if (stop.load()) return false;
        std::this_thread::sleep_for(kPollSlice);
      }
      try {
        open_link();
        note("reconnected to " + options.host + ":" + std::to_string(options.port));
        bool in_flight = false;
        {
          std::lock_guard<std::mutex> lock(mutex);
          in_flight = ticket != 0 && done_ticket < ticket;
        }
        request_id = 0;
        views.clear();
        if (in_flight) resend_at = std::chrono::steady_clock::now();  // send_newest sends it again
        return true;
      } catch (const std::exception& e) {
        why = e.what();
        retry = retryable(e);
      }
    }
    std::lock_guard<std::mutex> lock(mutex);
    failure = policy.attempts > 1 && retry ? "link lost after " + std::to_string(policy.attempts) + " tries: " + why
                                           : why;
    return false;
  }

  void note(const std::string& text) {
    std::lock_guard<std::mutex> lock(mutex);
    outbox.notes.push_back(text);
  }

  void finish_ticket() {
    failed_tries = 0;
    std::lock_guard<std::mutex> lock(mutex);
    done_ticket = std::max(done_ticket, ticket);
  }

  void send_newest() {
    std::optional<std::pair<uint64_t, ViewParams>> next;
    {
      std::lock_guard<std::mutex> lock(mutex);
      next.swap(inbox);
    }
    if (!next && resend_at && std::chrono::steady_clock::now() >= *resend_at) next.emplace(ticket, sent);
    if (!next) return;
    resend_at.reset();
    ticket = next->first;
    sent = next->second;
    request_id = client->request_view(sent);
    while (views.size() > 1) views.erase(views.begin());
    views[request_id] = SentView{ticket, sent, std::nullopt};
  }

  // After every send and poll: may the window thread's next interacting
  // request go out (ViewSource::next_view_due)?
  void update_due() {
    const bool due = client && client->next_view_due();
    std::lock_guard<std::mutex> lock(mutex);
    due_ticket = due ? ticket : 0;
  }

  void on_stage(const StageEvent& e) {
    const auto it = views.find(e.request_id);
    if (it == views.end()) return;  // not a request of this connection's views (cannot happen: the client filters)
    const SentView& from = it->second;
    const std::optional<v1::ViewHeader>& header = from.header;
    StageImage s;
    s.ticket = from.ticket;
    s.view = from.params;
    s.stats.request_id = e.request_id;
    s.stats.stage = e.stage;
    s.stats.interacting = from.params.interacting;
    s.stats.final = e.last;
    s.stats.bytes = e.bytes_received;
    s.stats.latency_ms = e.ms_since_request;
    s.stats.reconstruct_ms = e.reconstruction_ms;
    s.stats.coded = e.coded;
    s.stats.psnr_db = e.psnr_db;
    s.stats.level = e.level;
    if (header && e.coded) {
      s.stats.stages = 0;  // open-ended: one per refresh
      s.size = static_cast<int>(header->size());
      s.pixel_size = header->pixel_size();
      s.view.levels = static_cast<int>(header->levels());
    } else if (header) {
      const int levels = static_cast<int>(header->levels());
      s.stats.stages = stage_count(*header);
      s.size = static_cast<int>(header->size());
      s.pixel_size = header->pixel_size();
      s.view.levels = levels;
    }
    if (e.image) s.image = *e.image;
    if (e.last) failed_tries = 0;
    std::lock_guard<std::mutex> lock(mutex);
    // A newer view's stage has gone out: an older one would paint over it.
    if (s.ticket < shown_ticket) return;
    shown_ticket = s.ticket;
    if (e.last) done_ticket = std::max(done_ticket, s.ticket);
    outbox.stages.push_back(std::move(s));
  }

  void handle(const v1::ServerMessage& m) {
    if (m.has_view_header()) {
      const auto it = views.find(m.view_header().request_id());
      if (it != views.end()) it->second.header = m.view_header();
    }
    if (m.has_view_done() && m.view_done().request_id() == request_id && m.view_done().bands_sent() == 0)
      finish_ticket();
    if (!m.has_error()) return;
    const v1::ErrorReply& e = m.error();
    const std::string text = v1::ErrorCode_Name(e.code()) + ": " + e.message();
    // As a ProtocolError, so that reconnect() tells a server stopping from a token refused.
    if (e.fatal()) throw ProtocolError(e.code(), "server ended the session: " + text, true, e.request_id());
    if (e.request_id() != request_id || request_id == 0) {
      note("server: " + text);
      return;
    }
    if (e.code() == v1::ERROR_RATE_LIMITED) {
      // Dropped by the server; unless a newer request supersedes it, send it
      // again once the server's bucket has room.
      resend_at = std::chrono::steady_clock::now() +
                  std::chrono::microseconds(static_cast<long long>(resend_ms * 1000));
      return;
    }
    note("server refused the view: " + text);
    finish_ticket();
  }

  void run() {
    while (!stop.load()) {
      try {
        send_newest();
        update_due();
        try {
          if (auto m = client->poll(kPollSlice, [this](const StageEvent& e) { on_stage(e); })) handle(*m);
        } catch (const ProtocolError& e) {
          if (e.fatal()) throw;
          // A coded view the decoder refused: that view ends, the link goes on.
          note(std::string("view failed: ") + e.what());
          if (e.request_id() == request_id) finish_ticket();
        }
        update_due();
      } catch (const std::exception& e) {
        if (!reconnect(e)) return;
      }
    }
  }
};

StreamViewSource::StreamViewSource(const StreamSourceOptions& options) {
  StreamClientOptions c;
  c.host = options.host;
  c.port = static_cast<uint16_t>(options.port);
  c.viewport_width = options.viewport_width;
  c.viewport_height = options.viewport_height;
  c.token = options.token;
  c.tls = options.tls;
  c.client_name = options.client_name;
  c.compact_headers = true;  // the viewer reads size, pixel size and levels of a coded header, nothing else
  require(options.retries >= 0, "viewer link: retries must be >= 0");
  impl_ = std::make_unique<Impl>(c, options.dataset, options.retries);
  // The first connection under the same policy (as fwvr-client --retries):
  // a server that is still starting is waited for.
  std::optional<v1::DatasetInfo> opened;
  for (int attempt = 0; !opened; ++attempt) {
    try {
      opened = impl_->open_link();
    } catch (const std::exception& e) {
      if (!retryable(e) || attempt + 1 >= impl_->policy.attempts) throw;
      std::this_thread::sleep_for(retry_delay(impl_->policy, attempt, impl_->rng));
    }
  }
  const v1::ServerHello& hello = impl_->client->server_hello();
  const v1::DatasetInfo& dataset = *opened;

  info_.server = options.host + ":" + std::to_string(options.port);
  info_.dataset = dataset.name();
  for (int i = 0; i < 3 && i < dataset.dims_size(); ++i) info_.dims[i] = static_cast<int>(dataset.dims(i));
  for (int i = 0; i < 3 && i < dataset.spacing_size(); ++i) info_.spacing[i] = dataset.spacing(i);
  auto smaller = [](uint32_t a, uint32_t b) { return static_cast<int>(a && b ? std::min(a, b) : std::max(a, b)); };
  info_.max_image_size = smaller(hello.max_image_size(), dataset.max_image_size());
  info_.max_levels = smaller(hello.max_levels(), dataset.max_levels());
  info_.max_requests_per_second = hello.max_requests_per_second();
  info_.default_image_size = static_cast<int>(dataset.default_image_size());
  info_.default_pixel_size = dataset.default_pixel_size();
  if (info_.max_requests_per_second > 0)
    impl_->resend_ms = std::max(kMinResendMs, 1000.0 / info_.max_requests_per_second);

  impl_->thread = std::thread([impl = impl_.get()] { impl->run(); });
}

StreamViewSource::~StreamViewSource() {
  impl_->stop.store(true);
  if (impl_->thread.joinable()) impl_->thread.join();
}

uint64_t StreamViewSource::request(const ViewParams& request) {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  if (!impl_->failure.empty()) throw Error(impl_->failure);
  const uint64_t t = impl_->next_ticket++;
  impl_->inbox.emplace(t, request);
  impl_->newest_ticket = t;
  return t;
}

SourceUpdate StreamViewSource::poll() {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  SourceUpdate out;
  out.stages.swap(impl_->outbox.stages);
  out.notes.swap(impl_->outbox.notes);
  if (out.stages.empty() && out.notes.empty() && !impl_->failure.empty()) throw Error(impl_->failure);
  return out;
}

bool StreamViewSource::busy() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->failure.empty() && impl_->done_ticket < impl_->newest_ticket;
}

bool StreamViewSource::next_view_due() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  if (!impl_->failure.empty()) return true;  // request() then reports the failure
  if (impl_->inbox) return false;            // not sent yet
  return impl_->done_ticket >= impl_->newest_ticket || impl_->due_ticket == impl_->newest_ticket;
}

}  // namespace fwvr
