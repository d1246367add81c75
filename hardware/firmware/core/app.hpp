// The firmware's application: parameter table + request dispatcher + storage + experiments
// (Controller<T>, limits, watchdog) behind the board interface of hal.hpp. It answers the
// requests of hardware/PROTOCOL.md as hardware/emulator.py does, byte for byte: seq echo, the
// last-reply memory (a repeat of the last (seq, type) gets the same reply bytes and has no second
// effect; HELLO is always answered afresh and clears it), every request's payload length, ERROR
// codes and messages, BUSY while an experiment runs, TELEMETRY on the rig's own counter, the
// boot HELLO with seq 0 and the storage state. Ownership: each HELLO opens a session (its token
// in the reply) and COMMIT applies the staging only when it names the current session and the
// number of values staged in it (else ERROR SESSION, nothing applied); START's ACK carries a
// run token and only HEARTBEATs carrying it feed the watchdog; ESTOP stops the motor whatever
// else the frame says (a repeat, a bad payload).
//
// The board calls begin() once, poll() as often as it can and tick() every dt_us() µs. While no
// experiment runs, tick() only holds the motor off. No heap; ≈ 8 KB of buffers plus the
// controller (13.3 KB in all for float, plus the storage's 0.5 KB choice scratch); ≈ 3.0 KB of
// stack at most (a SAVE that reads a slot failing its checks: poll → handle → answer → save →
// choose → check_all → check_param → add_g, summed from arm-none-eabi-g++ -Os -fstack-usage of
// the qemu rig's build; 2.4 KB before the stored sets were checked, issue 23).
#pragma once
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>

#include "controller.hpp"
#include "excitation.hpp"
#include "frames.hpp"
#include "hal.hpp"
#include "limits.hpp"
#include "messages.hpp"
#include "params_table.hpp"
#include "storage.hpp"
#include "text.hpp"

namespace fpic {

constexpr double kPi = 3.14159265358979323846;
constexpr std::int32_t kCountsPerRev = 2096;  // the rig's encoder (fpic_jax.SensingParams)
constexpr double kResolution = 2.0 * kPi / kCountsPerRev;  // [rad/count]
constexpr std::size_t kTxBuffer = 4096;    // bytes of replies and telemetry awaiting the link
constexpr std::size_t kReplyCache = 256;   // the last reply, for a retried request
constexpr std::size_t kTelemetryReserve = 512;  // room kept free for replies and END frames
constexpr std::size_t kRxPerPoll = 512;         // bytes read per poll() at most
static_assert(kBuffer <= kMaxHistory, "the table's largest H must fit the controller's history");

// The wire's experiments (fpic_jax.RIG_EXPERIMENTS): closed loop, then the open-loop
// excitations chirp, prbs, steps, ramp, reversals (kFirstExcitation + ExcitationKind).
enum Experiment : std::uint8_t {
    kTrajectory = 0,
    kSetpoints = 1,
    kFirstExcitation = 2,
    kExperiments = 7
};

// The nominal trajectory at t [s]: position, velocity, acceleration (fpic_jax._reference).
template <typename T>
struct Reference {
    T q, qd, qdd;
};

template <typename T>
Reference<T> reference(std::uint8_t kind, double t) {
    if (kind == kTrajectory) {  // 4π·cos(0.2πt)
        const T a = T(4.0 * kPi), w = T(0.2 * kPi), wt = T(0.2 * kPi * t);
        const T c = std::cos(wt), s = std::sin(wt);
        return {a * c, -a * w * s, -a * w * w * c};
    }
    // Set-points 45°, 90°, −90° from t = 0, 5, 10 s.
    const T level = t >= 10.0 ? T(-kPi / 2) : t >= 5.0 ? T(kPi / 2) : T(kPi / 4);
    return {level, T(0), T(0)};
}

// Ctl: the controller type, Controller<T> (floating-point weighted sum) by default, or
// FixedSumController<T> (the integer weighted sum: about 6x fewer instructions at H = 350 on a
// Cortex-M3 without FPU; what the DUE sketch runs).
template <typename T, typename Board, typename Ctl = Controller<T>>
class App {
public:
    explicit App(Board& board) : board_(board), storage_(board) {}

    // Boot: everything reset, the stored set loaded when valid for this schema (else the
    // defaults), the boot HELLO (seq 0) queued.
    void begin() {
        table_.reset();   // (not a fresh ParamTable: that would be a 17 KB temporary)
        reader_.reset();  // (not a fresh FrameReader: that would be a 2 KB temporary)
        tx_head_ = tx_len_ = 0;
        cache_len_ = 0;
        tx_seq_ = 0;
        running_ = false;
        estop_latched_ = false;  // (RAM: a reboot, which stops everything, clears it)
        tx_dropped_ = 0;
        session_ = staged_ = run_token_ = tokens_ = 0;
        storage_state_ = boot_storage();
        board_.pwm_write(0.0f);
        Writer w{payload_, sizeof payload_};
        hello_payload(w);
        send_frame(0, kHello, payload_, w.n);
    }

    // Serial in (every complete frame answered; at most kRxPerPoll bytes, so that a flood on
    // a fast link cannot starve the control loop), the watchdog, serial out.
    void poll() {
        std::uint8_t buf[64];
        for (std::size_t total = 0; total < kRxPerPoll;) {
            const std::size_t n = board_.serial_read(buf, sizeof buf);
            for (std::size_t i = 0; i < n; ++i)
                if (reader_.feed(buf[i])) handle(reader_.frame());
            total += n;
            if (n < sizeof buf) break;
        }
        if (running_ && watchdog_.expired(board_.micros())) end(kFlagWatchdog);
        flush();
    }

    // One control period: a control step of the running experiment (encoder → PWM), or the
    // motor held off.
    void tick() {
        if (!running_) {
            board_.pwm_write(0.0f);
            return;
        }
        if (watchdog_.expired(board_.micros())) {
            end(kFlagWatchdog);
            return;
        }
        if (experiment_ >= kFirstExcitation) {
            open_loop_tick();
            return;
        }
        const std::uint32_t i = step_;
        const double t = double(i) * dt_;
        const Reference<T> r = reference<T>(experiment_, t);
        const std::int32_t count = board_.encoder_count() - count0_ + q0_counts_;
        const ControllerOutput<T> o = ctrl_.step_count(count, r.q, r.qd, r.qdd, i == 0);
        const T u = limit_pwm(limits_, o.q_meas, o.qd_meas, o.qdd_def);
        // the core's own bits: non-finite, R exceeded, and DIVERGED when the fixed-point
        // history clipped a sample (beyond ±2048 rad or rad/s)
        std::uint16_t core = std::uint16_t(o.status & (kNonfinite | kDiverged | kRExceeded));
        if (std::fabs(o.e_meas) > T(kMaxError)) core |= kFlagDiverged;
        if (std::fabs(u) > T(kPwmFullScale)) core |= kFlagSaturated;
        status_ |= core;  // sticky, as the core's status
        Sample s;
        s.step = i;
        s.t = float(t);
        s.q_nom = float(r.q);
        s.q = float(o.q_meas);
        s.e = float(o.e_meas);
        s.pwm = float(u);
        s.qdd_des = float(o.qdd_des);
        s.qdd_def = float(o.qdd_def);
        s.qd = float(o.qd_meas);
        s.qdd = float(o.qdd_meas);
        s.angle = float(o.angle);
        s.flags = std::uint16_t(status_ | limit_flags(limits_, o.q_meas, o.qd_meas, o.qdd_def));
        finish_tick(s, u);
    }

    bool running() const { return running_; }
    // The applied control period [µs] (the board's tick timer).
    std::uint32_t dt_us() const {
        return std::uint32_t(table_[kP_dt] * 1e6 + 0.5);
    }
    const ParamTable& table() const { return table_; }
    const FrameReader& reader() const { return reader_; }
    // Frames not sent for lack of room (telemetry skipped, or a reply that found no room).
    std::uint32_t tx_dropped() const { return tx_dropped_; }
    std::size_t tx_pending() const { return tx_len_; }

private:
    // -- requests -------------------------------------------------------------------------------

    void handle(const Frame& f) {
        const bool ours = f.version == kProtocolVersion;
        if (f.type == kEstop && ours) {  // at once, whatever else the frame says, and latched:
            end(kFlagEstop);              // START refused until RESET
            estop_latched_ = true;
        }
        if (f.type == kHeartbeat) {  // only the run's owner feeds the watchdog; never a reply
            if (ours && running_ && f.payload_len == kTokenPayload &&
                get_u16(f.payload) == run_token_)
                watchdog_.feed(board_.micros());
            return;
        }
        if (f.type == kHello) {
            cache_len_ = 0;  // a new session is never answered from the old one's cache
        } else if (cache_len_ && cache_seq_ == f.seq && cache_type_ == f.type) {
            queue(cache_, cache_len_);  // a retry: the same answer, no second effect
            return;
        }
        Writer w{payload_, sizeof payload_};
        Error err;
        std::uint8_t type = answer(f, w, err);
        if (type == kErrorFrame) {
            w = Writer{payload_, sizeof payload_};
            w.put(err.code);
            w.put(f.type);
            w.put(err.index);
            const std::size_t n = err.msg.n < kMaxMessage ? err.msg.n : kMaxMessage;
            w.bytes(reinterpret_cast<const std::uint8_t*>(err.msg.s), n);
        }
        const std::size_t n = frame_encode(kProtocolVersion, f.seq, type, payload_, w.n, wire_,
                                           sizeof wire_);
        queue(wire_, n);
        if (f.type != kHello && n <= sizeof cache_) {
            std::memcpy(cache_, wire_, n);
            cache_len_ = n;
            cache_seq_ = f.seq;
            cache_type_ = f.type;
        } else {
            cache_len_ = 0;
        }
    }

    static std::uint8_t fail(Error& err, std::uint8_t code, const char* msg) {
        err.code = code;
        err.index = kNoParam;
        err.msg.add(msg);
        return kErrorFrame;
    }

    // The reply's type, its payload in w (ACK: the request type first), or kErrorFrame and err.
    std::uint8_t answer(const Frame& f, Writer& w, Error& err) {
        if (f.version != kProtocolVersion) {
            err.code = kErrBadVersion;
            err.msg.add("protocol version ").add_int(f.version);
            err.msg.add(" not supported (this rig speaks ").add_int(kProtocolVersion).add(')');
            return kErrorFrame;
        }
        const int size = request_payload(f.type);
        if (size < 0 || f.type == kHeartbeat) return unknown_type(f, err);
        if (f.type == kKernel) {  // the header, then count values of the kind's size
            std::size_t want = kKernelHeader;
            if (f.payload_len >= kKernelHeader)
                want += std::size_t(f.payload[5]) * kernel_value_size(f.payload[0]);
            if (f.payload_len != want) {
                err.code = kErrBadPayload;
                err.msg.add("KERNEL payload must be ");
                if (f.payload_len < kKernelHeader) err.msg.add("at least ");
                err.msg.add_int(static_cast<long long>(want)).add(" bytes, got ");
                err.msg.add_int(static_cast<long long>(f.payload_len));
                return kErrorFrame;
            }
        } else if (f.payload_len != std::size_t(size)) {
            err.code = kErrBadPayload;
            err.msg.add(frame_type_name(f.type)).add(" payload must be ").add_int(size);
            err.msg.add(" bytes, got ").add_int(static_cast<long long>(f.payload_len));
            return kErrorFrame;
        }
        const bool busy_type = f.type == kCommit || f.type == kLoad || f.type == kStart;
        if (busy_type && running_)
            return fail(err, kErrBusy, "an experiment is running: STOP it first");
        switch (f.type) {
            case kHello:  // a new session: its token, the staging discarded
                session_ = next_token();
                staged_ = 0;
                table_.discard();
                hello_payload(w);
                return kHello;
            case kSet: {
                if (!table_.stage(f.payload[0], get_f64(f.payload + 1), err)) return kErrorFrame;
                staged_ = std::uint16_t(staged_ + 1);
                w.put(kSet);
                w.bytes(f.payload, kSetPayload);
                return kAck;
            }
            case kCommit:
                if (!session_holds(get_u16(f.payload), get_u16(f.payload + 2), err))
                    return kErrorFrame;
                if (!table_.commit(err)) return kErrorFrame;
                staged_ = 0;
                w.put(kCommit);
                put_hash(w);
                return kAck;
            case kKernel: {  // one chunk, counted as one staged value
                std::uint16_t received = 0;
                const std::uint16_t n = get_u16(f.payload + 1);
                if (!table_.stage_kernel(f.payload[0], n, get_u16(f.payload + 3), f.payload[5],
                                         f.payload + kKernelHeader, &received, err))
                    return kErrorFrame;
                staged_ = std::uint16_t(staged_ + 1);
                w.put(kKernel);
                w.put(f.payload[0]);
                w.u16(n);
                w.u16(received);
                return kAck;
            }
            case kKernelGet: {  // a chunk of the applied kernel from the offset
                const Kernel& k = table_.kernel();
                const std::uint16_t offset = get_u16(f.payload);
                if (offset > k.n) {
                    err.code = kErrBadParam;
                    err.index = kNoParam;
                    err.msg.add("kernel offset ").add_int(offset).add(" beyond n = ").add_int(k.n);
                    return kErrorFrame;
                }
                const std::size_t size = kernel_value_size(k.kind);
                std::size_t count = 0;
                if (size) {
                    count = std::size_t(k.n - offset);
                    const std::size_t room = (kMaxPayload - 1 - kKernelHeader) / size;
                    if (count > 255) count = 255;
                    if (count > room) count = room;
                }
                w.put(kKernelGet);
                w.put(k.kind);
                w.u16(k.n);
                w.u16(offset);
                w.put(std::uint8_t(count));
                encode_kernel(w, k, offset, count);
                return kAck;
            }
            case kGet:
                w.put(kGet);
                w.put(std::uint8_t(kParamCount));
                for (std::size_t i = 0; i < kParamCount; ++i) w.f64(table_[i]);
                return kAck;
            case kHash:
                w.put(kHash);
                put_hash(w);
                return kAck;
            case kSave: {
                std::uint32_t gen = 0;
                if (storage_.save(table_.schema_hash_bytes(), table_.applied(), table_.kernel(),
                                  &gen) != kStoreOk)
                    return fail(err, kErrStorage, "cannot write the parameter storage (flash)");
                storage_state_ = kStorageOk;
                w.put(kSave);
                w.u32(gen);
                put_hash(w);
                return kAck;
            }
            case kLoad: {
                Choice c;
                if (!storage_.choose(table_.schema_hash_bytes(), c))
                    return fail(err, kErrStorage, "cannot read the parameter storage (flash)");
                if (c.slot < 0) {
                    err = c.why;
                    return kErrorFrame;
                }
                const Stored& s = c.stored;
                if (!table_.replace(s.values, s.kernel, err)) return kErrorFrame;
                staged_ = 0;
                storage_state_ = kStorageOk;
                w.put(kLoad);
                w.u32(s.generation);
                put_hash(w);
                return kAck;
            }
            case kStart:
                if (estop_latched_)
                    return fail(err, kErrEstopped,
                                "emergency stop latched: START refused until RESET (fpic rig "
                                "reset), after checking the rig");
                if (!start(f, err)) return kErrorFrame;
                run_token_ = next_token();
                w.put(kStart);
                w.u16(run_token_);
                return kAck;
            case kStop:
                end(kFlagStopped);
                w.put(kStop);
                return kAck;
            case kEstop:  // handle() has stopped the motor and set the latch
                w.put(kEstop);
                return kAck;
            case kReset:  // the ESTOP latch cleared; the ACK says whether it was set
                w.put(kReset);
                w.put(estop_latched_ ? 1 : 0);
                estop_latched_ = false;
                return kAck;
            default:
                return unknown_type(f, err);
        }
    }

    static std::uint8_t unknown_type(const Frame& f, Error& err) {
        err.code = kErrUnknownType;
        err.msg.add("frame type ");
        const char* name = frame_type_name(f.type);
        if (name) {
            err.msg.add(name);
        } else {
            static constexpr char hex[] = "0123456789abcdef";
            err.msg.add("0x").add(hex[f.type >> 4]).add(hex[f.type & 15]);
        }
        err.msg.add(" is not a request");
        return kErrorFrame;
    }

    // Whether a COMMIT of (session, staged) may apply the staging: it names the current session
    // and the number of values staged in it; else ERROR SESSION (emulator._session_error).
    bool session_holds(std::uint16_t session, std::uint16_t staged, Error& err) {
        if (session != session_) {
            err.msg.add("COMMIT of session ").add_int(session).add(", but session ");
            err.msg.add_int(session_).add(" holds the staged values (another client said HELLO)");
        } else if (staged != staged_) {
            err.msg.add("COMMIT of ").add_int(staged).add(" staged value(s), but session ");
            err.msg.add_int(session_).add(" holds ").add_int(staged_);
            err.msg.add(" staged (another client's SETs)");
        } else {
            return true;
        }
        err.code = kErrSession;
        err.index = kNoParam;
        err.msg.add(": nothing applied; reconnect");
        return false;
    }

    // Session and run tokens: 1, 2, … 65535, 1, … (one counter since boot; never 0).
    std::uint16_t next_token() {
        tokens_ = std::uint16_t(tokens_ % 0xFFFF + 1);
        return tokens_;
    }

    // The usable stored set (storage.choose: this schema, passing the wire's checks, the newest
    // such; else the defaults kept); the storage state HELLO reports (emulator._boot_storage).
    std::uint8_t boot_storage() {
        Choice c;
        if (!storage_.choose(table_.schema_hash_bytes(), c)) return kStorageCorrupt;
        if (c.slot < 0) return c.state;
        Error ignored;
        if (!table_.replace(c.stored.values, c.stored.kernel, ignored)) return kStorageCorrupt;
        return c.state;
    }

    void hello_payload(Writer& w) {
        for (std::uint8_t v : kFirmwareVersion) w.put(v);
        w.put(kProtocolVersion);
        w.bytes(table_.schema_hash_bytes(), kHashSize);
        w.u16(std::uint16_t(kMaxPayload));
        w.u16(std::uint16_t(kBuffer));
        w.u16(session_);
        w.put(storage_state_);
        w.put(estop_latched_ ? 1 : 0);
        encode_schema(w);
    }

    void put_hash(Writer& w) {
        std::uint8_t h[kHashSize];
        table_.hash(h);
        w.bytes(h, kHashSize);
    }

    // -- experiments ----------------------------------------------------------------------------

    bool start(const Frame& f, Error& err) {
        const std::uint8_t kind = f.payload[0];
        const double duration = double(get_f32(f.payload + 1));
        const std::uint16_t decimation = std::uint16_t(f.payload[5] | f.payload[6] << 8);
        err.code = kErrBadParam;
        err.index = kNoParam;
        if (kind >= kExperiments) {
            err.msg.add("experiment must be 0 (trajectory), 1 (setpoints), 2 (chirp), 3 (prbs), ");
            err.msg.add("4 (steps), 5 (ramp) or 6 (reversals), got ").add_int(kind);
            return false;
        }
        if (!(is_finite(duration) && duration > 0 && duration <= kMaxDuration)) {
            err.msg.add("duration must be in (0, ").add_g(kMaxDuration).add("] s, got ");
            err.msg.add_g(duration);
            return false;
        }
        if (decimation < 1) {
            err.msg.add("decimation must be \xE2\x89\xA5 1");  // ≥
            return false;
        }
        const double dt = table_[kP_dt];
        const double steps = duration / dt;
        long long n = static_cast<long long>(steps);  // round half to even, as Python's round
        const double frac = steps - double(n);
        if (frac > 0.5 || (frac == 0.5 && (n & 1))) ++n;
        if (n < 1) {
            err.msg.add("experiment cannot start: T = ").add_g(duration);
            err.msg.add(" s is shorter than one control period dt = ").add_g(dt).add(" s");
            return false;
        }
        if (kind >= kFirstExcitation) {  // open loop: the encoder chain and the generator only
            ctrl_.sensing.configure(T(table_[kP_f_c]), T(dt), T(kResolution));
            excitation_.configure(std::uint8_t(kind - kFirstExcitation), table_[kP_exc_amp],
                                  table_[kP_exc_f0], table_[kP_exc_f1], dt, std::uint32_t(n));
        } else if (!configure_controller(err)) {
            return false;
        }
        limits_ = {T(table_[kP_pwm_limit]), T(table_[kP_vel_limit]), T(table_[kP_pos_limit])};
        experiment_ = kind;
        n_steps_ = std::uint32_t(n);
        decimation_ = decimation;
        dt_ = dt;
        step_ = 0;
        status_ = 0;
        have_last_ = false;
        // The shaft is where the experiment starts (homed): q(0) = q^N(0), in whole counts
        // (open loop: where it is, q = 0).
        count0_ = board_.encoder_count();
        q0_counts_ = kind == kTrajectory ? 2 * kCountsPerRev : 0;  // 4π
        watchdog_.timeout_us = std::uint32_t(table_[kP_watchdog_ms]) * 1000u;
        watchdog_.feed(board_.micros());
        running_ = true;
        return true;
    }

    // The controller of a closed-loop experiment from the applied table (false: err says why).
    bool configure_controller(Error& err) {
        ControllerParams<T> p{};
        const int controller = int(table_[kP_controller]);
        const int deformation = int(table_[kP_deformation]);
        if (controller != 0 && controller != 2) {
            err.msg.add("experiment cannot start: controller ");
            err.msg.add(kSchema[kP_controller].names[controller]);
            err.msg.add(" is not in this firmware (pid, wspd)");
            return false;
        }
        if (deformation == 1) {
            err.msg.add("experiment cannot start: deformation linear is not in this firmware ");
            err.msg.add("(rotation, none)");
            return false;
        }
        p.block = controller == 0 ? kBlockPID : kBlockWSPD;
        p.deformation = deformation == 0 ? kDeformRotation : kDeformNone;
        p.H = int(table_[kP_H]);
#define FPIC_COPY_REAL(name) p.name = T(table_[kP_##name]);
        FPIC_FIRMWARE_TABLE_REALS(FPIC_COPY_REAL)
#undef FPIC_COPY_REAL
        p.resolution = T(kResolution);
        p.pwm_limit = T(kPwmFullScale);  // SATURATED at the bridge's range (table's: limits_)
        if (!ctrl_.configure(p, &table_.kernel())) {
            err.msg.add("experiment cannot start: the controller refused the applied set");
            return false;
        }
        return true;
    }

    // One control period of an open-loop experiment (rig_model.OpenLoopExperiment): the
    // encoder chain measures, the generator's duty goes through the rig's limits. Status:
    // NONFINITE on a non-finite reading, DIVERGED beyond 100 rad; POS_LIMIT (|q| > pos_limit)
    // ends the run like every fault.
    void open_loop_tick() {
        const std::uint32_t i = step_;
        const std::int32_t count = board_.encoder_count() - count0_;
        const Measurement<T> m = ctrl_.sensing.measure_count(count, i == 0, T(dt_));
        const double x = excitation_.next();
        const T u = limit_pwm(limits_, m.q, m.qd, T(x));
        std::uint16_t core = 0;
        if (!(std::isfinite(m.q) && std::isfinite(m.qd) && std::isfinite(m.qdd_prev)))
            core |= kNonfinite;
        if (std::fabs(m.q) > T(kMaxError)) core |= kFlagDiverged;
        status_ |= core;
        Sample s;
        s.step = i;
        s.t = float(double(i) * dt_);
        s.q_nom = 0.0f;
        s.q = float(m.q);
        s.e = float(-m.q);
        s.pwm = float(u);
        s.qdd_des = float(x);
        s.qdd_def = float(x);
        s.qd = float(m.qd);
        s.qdd = float(m.qdd_prev);
        s.angle = 0.0f;
        s.flags = std::uint16_t(status_ | limit_flags(limits_, m.q, m.qd, T(x)));
        finish_tick(s, u);
    }

    // The end of every control period: the sample kept, a fault or the last step ends the
    // run, else the duty applied and the sample sent (every decimation-th step).
    void finish_tick(const Sample& s, T u) {
        last_ = s;
        have_last_ = true;
        ++step_;
        const std::uint16_t fault = s.flags & kFaults;
        if (fault) {
            end(fault);
            return;
        }
        board_.pwm_write(float(u));
        if (s.step + 1 == n_steps_) {
            end(0);  // the final sample goes out with END
            return;
        }
        if (s.step % decimation_ == 0) {
            if (tx_free() >= kTelemetryReserve) send_telemetry(s);
            else ++tx_dropped_;  // the link is behind: telemetry is best effort
        }
    }

    // Motor off; the last sample goes out with END and the reason (step 0 at rest when no
    // control step ran yet).
    void end(std::uint16_t reason) {
        if (!running_) return;
        running_ = false;
        board_.pwm_write(0.0f);
        Sample s = have_last_ ? last_ : Sample{0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0};
        s.flags = std::uint16_t(s.flags | reason | kFlagEnd);
        send_telemetry(s);
    }

    void send_telemetry(const Sample& s) {
        std::uint8_t buf[kTelemetrySize];
        Writer w{buf, sizeof buf};
        pack_sample(s, w);
        send_frame(tx_seq_, kTelemetry, buf, w.n);
        tx_seq_ = std::uint16_t(tx_seq_ + 1);
    }

    // -- output ---------------------------------------------------------------------------------

    void send_frame(std::uint16_t seq, std::uint8_t type, const std::uint8_t* payload,
                    std::size_t n) {
        const std::size_t k =
            frame_encode(kProtocolVersion, seq, type, payload, n, wire_, sizeof wire_);
        queue(wire_, k);
    }

    std::size_t tx_free() const { return kTxBuffer - tx_len_; }

    // Appends whole frames only; a frame that finds no room (after a flush) is dropped and
    // counted (the host retries a request; telemetry is best effort).
    void queue(const std::uint8_t* data, std::size_t n) {
        if (n > tx_free()) flush();
        if (n > tx_free()) {
            ++tx_dropped_;
            return;
        }
        for (std::size_t i = 0; i < n; ++i) tx_[(tx_head_ + tx_len_ + i) % kTxBuffer] = data[i];
        tx_len_ += n;
    }

    void flush() {
        while (tx_len_) {
            const std::size_t run = tx_head_ + tx_len_ <= kTxBuffer ? tx_len_ : kTxBuffer - tx_head_;
            const std::size_t k = board_.serial_write(tx_ + tx_head_, run);
            tx_head_ = (tx_head_ + k) % kTxBuffer;
            tx_len_ -= k;
            if (k < run) break;
        }
    }

    Board& board_;
    SlotStorage<Board> storage_;
    ParamTable table_;
    FrameReader reader_;
    Ctl ctrl_;
    Excitation excitation_;
    RigLimits<T> limits_{};
    Watchdog watchdog_;
    Sample last_{};
    bool have_last_ = false;
    bool running_ = false;
    bool estop_latched_ = false;  // set by every ESTOP; START refused until RESET
    std::uint8_t experiment_ = 0;
    std::uint16_t decimation_ = 1;
    std::uint16_t status_ = 0;
    std::uint16_t tx_seq_ = 0;
    std::uint32_t n_steps_ = 0;
    std::uint32_t step_ = 0;
    double dt_ = 0.004;
    std::int32_t count0_ = 0;
    std::int32_t q0_counts_ = 0;
    std::uint32_t tx_dropped_ = 0;
    std::uint16_t session_ = 0;    // the current session's token (0: none since boot)
    std::uint16_t staged_ = 0;     // SETs staged since its HELLO, its last COMMIT or a LOAD
    std::uint16_t run_token_ = 0;  // the running experiment's (HEARTBEATs must carry it)
    std::uint16_t tokens_ = 0;     // the last token handed out
    std::uint8_t storage_state_ = kStorageBlank;
    std::uint8_t payload_[kMaxPayload] = {};
    std::uint8_t wire_[kMaxWireFrame] = {};
    std::uint8_t tx_[kTxBuffer] = {};
    std::size_t tx_head_ = 0;
    std::size_t tx_len_ = 0;
    std::uint8_t cache_[kReplyCache] = {};
    std::size_t cache_len_ = 0;
    std::uint16_t cache_seq_ = 0;
    std::uint8_t cache_type_ = 0;
};

}  // namespace fpic
