//! The page's state and the one way it changes: [`Page::reduce`] applies an [`Action`] (a
//! click, a key, an animation frame, a message from the bridge) and says what to do outside
//! (the [`Effect`]s: the address bar, the clipboard, the socket, the next frame) and whether
//! to redraw. No DOM here: [`Store`] owns the page and performs the effects, so the reducer
//! runs (and is tested) on its own.

use std::cell::{Ref, RefCell};
use std::rc::Rc;

use catheter_core::lattice;
use catheter_core::link::{AgentKind, Notice, PlantKind, Setup, Speed, TaskKind};
use catheter_core::rig::ServoCommand;
use catheter_core::runner::Models;
use catheter_core::tasks;
use catheter_wire::{ClientMsg, ServerMsg};

use crate::rig::{Conn, RigLink, Socket, SocketEvent};
use crate::run_loop::{self, RunLoop, BURST_MS, MAX_SPEED_REDRAW_MS};
use crate::session::Session;
use crate::shadow::Shadow;

/// What can happen to the page.
#[derive(Clone, Debug)]
pub enum Action {
    /// The playground is on screen: play the opening link (and connect, when it runs on the
    /// rig and the page knows its bridge).
    Mounted,
    /// The playground leaves the screen: its runs stop and its bridge connection closes.
    Unmounted,
    /// A new setup (the controls): the runs restart.
    Restart(Setup),
    /// A link opened in the page (a new fragment in the address bar), with its notices.
    OpenLink(Setup, Vec<Notice>),
    /// Run or pause.
    Play(bool),
    /// One step, paused.
    Step,
    /// Back to the start, paused.
    Reset,
    /// Make the share link.
    Share,
    /// A manual action (dθ1, dθ3), deg.
    Act([f64; 2]),
    /// The goal dropped at (mm).
    MoveGoal([f64; 2]),
    /// The start marker dropped at (mm): the runs restart from the nearest command that
    /// settles the tip there.
    MoveStart([f64; 2]),
    /// Drawing mode on or off.
    Drawing(bool),
    /// A path drawn with the pointer (mm, as it went).
    Path(Vec<[f64; 2]>),
    /// An animation frame at `now_ms`, `gap_ms` after the one before.
    Frame {
        /// Its time, ms.
        now_ms: f64,
        /// Since the frame before, ms (`None`: the first of a run of frames).
        gap_ms: Option<f64>,
    },
    /// The page knows its set: the bridge that served it offers none, or its set did not load
    /// (a set that loads starts another playground). A rig link connects now.
    SetSettled,
    /// Connect to the bridge at (url, token).
    Connect(String, String),
    /// E-stop the rig.
    Estop,
    /// Arm the rig after an e-stop.
    Arm,
    /// Make the board's first move after it powered up.
    FirstMove,
    /// Record runs on the rig or not.
    Record(bool),
    /// The socket opened.
    SocketOpened,
    /// A message from the bridge (or why it could not be read), heard at `now_ms`.
    Heard(Box<Result<ServerMsg, String>>, f64),
    /// The socket closed, or could not open (why).
    SocketClosed(Option<String>),
    /// An e-stop was written but the socket could not send it (it was closing).
    EstopNotSent,
    /// The window was resized: redraw (the charts take its width).
    Resized,
    /// Trial logs chosen to replay with the shadow: (file name, bytes), or why they could not
    /// be read.
    Replay(Result<Vec<(String, Vec<u8>)>, String>),
    /// A diagnosis of the session named these operators: the shadow runs with them too.
    Calibrated(catheter_core::surrogate::calibration::Calibration),
}

/// What the page does outside its state after an action.
#[derive(Clone, Debug, PartialEq)]
pub enum Effect {
    /// Show this link in the address bar (without a reload).
    ShowLink(String),
    /// Copy this text to the clipboard.
    Copy(String),
    /// Open a websocket to this address (closing any other).
    OpenSocket(String),
    /// Close the websocket.
    CloseSocket,
    /// Ask for the next animation frame.
    NextFrame,
    /// Stop the animation frames for good.
    StopFrames,
}

/// What an action did: the effects, and whether the screen shows something new.
#[derive(Debug, Default, PartialEq)]
pub struct Reduced {
    /// In order.
    pub effects: Vec<Effect>,
    /// Redraw.
    pub render: bool,
}

/// The page's whole state.
pub struct Page {
    /// The model set the playground runs.
    pub models: Rc<Models>,
    /// The runs.
    pub session: Session,
    /// The bridge connection and the rig run's phase.
    pub rig: RigLink,
    /// The surrogate's shadow of the session (on the rig, on the twin, or of a recording).
    pub shadow: Shadow,
    /// A recording being replayed with the shadow.
    pub replay: Option<crate::replay::Replay>,
    /// Why the files chosen to replay were refused.
    pub replay_error: Option<String>,
    /// The session build the shadow's current twin trial is of.
    shadow_build: u64,
    /// Drawing a path with the pointer.
    pub drawing: bool,
    /// The share link last made.
    pub link: Option<String>,
    /// The page's address without fragment or query (links are made on it).
    base: String,
    /// When the last redraw was asked for, ms.
    last_redraw_ms: f64,
    /// The page has had its first animation frame (in which the browser paints the page it
    /// has just built), and the frame after it (the first the runs are timed in) has come.
    first_frame_seen: bool,
    timing_from_next: bool,
    /// Counts the changes the screen has not shown (see [`PageRef`]).
    generation: u64,
    /// The page does not know its set yet: the bridge's may still be loading (see
    /// [`Action::SetSettled`]).
    pub set_pending: bool,
}

impl Page {
    /// The page running `session` on `models`, its links made on `base`.
    pub fn new(models: Rc<Models>, session: Session, rig: RigLink, base: String) -> Page {
        let shadow = Shadow::new(&models);
        Page {
            models,
            session,
            rig,
            shadow,
            replay: None,
            replay_error: None,
            shadow_build: 0,
            drawing: false,
            link: None,
            base,
            last_redraw_ms: f64::NEG_INFINITY,
            first_frame_seen: false,
            timing_from_next: false,
            generation: 0,
            set_pending: false,
        }
    }

    /// The link of the runs as they stand.
    pub fn current_link(&self) -> String {
        self.session.link_setup().to_link(&self.base)
    }

    /// The number of changes so far.
    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// Apply `action`.
    pub fn reduce(&mut self, action: Action) -> Reduced {
        let mut out = Reduced { effects: Vec::new(), render: true };
        match action {
            Action::Mounted => {
                self.ensure(&mut out);
                // Opened on the rig from the bridge's URL (it holds the token): connect, once the
                // page knows its set. The run itself waits for the visitor's click.
                self.auto_connect(&mut out);
            }
            Action::Unmounted => {
                self.session.playing = false;
                self.rig.close();
                out.effects.extend([Effect::CloseSocket, Effect::StopFrames]);
                out.render = false;
            }
            Action::Restart(setup) => self.restart(setup, &mut out),
            Action::OpenLink(setup, notices) => {
                self.session.notices = notices;
                self.session.timing = Default::default();
                self.restart(setup, &mut out);
            }
            Action::Play(on) => self.play(on, &mut out),
            Action::Step => {
                // On the rig a step is one period of the bridge's loop: the run stops where it
                // stands (run it again to go on).
                if self.session.setup.plant == PlantKind::Rig {
                    self.rig.stop(&mut self.session);
                } else {
                    self.session.playing = false;
                    self.session.step();
                }
            }
            Action::Reset => {
                self.rig.stop(&mut self.session);
                self.session.rebuild(&self.models);
            }
            Action::Share => {
                let l = self.current_link();
                out.effects.extend([Effect::ShowLink(l.clone()), Effect::Copy(l.clone())]);
                self.link = Some(l);
            }
            Action::Act(a) => {
                self.session.act(a);
            }
            Action::MoveGoal(g) => {
                let s = &mut self.session;
                let was_playing = s.playing;
                s.move_goal(g, &self.models);
                s.playing = (was_playing || s.runs.first().is_some_and(|r| r.trace().steps() == 0)) && !s.idle();
                out.effects.push(Effect::ShowLink(self.current_link()));
                self.ensure(&mut out);
            }
            Action::MoveStart(at) => self.move_start(at, &mut out),
            Action::Drawing(on) => self.drawing = on,
            Action::Path(pts) => {
                let mut setup = self.session.setup.clone();
                let wps = tasks::resample_path(&pts, setup.waypoints);
                self.drawing = false;
                if wps.len() >= 2 && wps.first() != wps.last() {
                    setup.task = TaskKind::Drawn;
                    setup.path_mm = wps;
                    self.restart(setup, &mut out);
                }
            }
            Action::Frame { now_ms, gap_ms } => self.frame(now_ms, gap_ms, &mut out),
            Action::SetSettled => {
                self.set_pending = false;
                self.auto_connect(&mut out);
            }
            Action::Connect(url, token) => {
                self.rig.url = url;
                self.rig.token = token;
                self.connect(&mut out);
            }
            Action::Estop => {
                self.rig.estop();
                self.session.playing = false;
            }
            Action::Arm => self.rig.arm(),
            Action::FirstMove => self.rig.first_move(),
            Action::Record(on) => self.rig.record = on,
            Action::SocketOpened => self.rig.opened(),
            Action::Heard(m, now_ms) => match *m {
                Ok(ServerMsg::Rows(r)) => self.shadow.on_rows(r),
                Ok(m) => self.rig.heard(m, &mut self.session, &self.models, now_ms),
                Err(why) => self.rig.error = Some(why),
            },
            Action::Calibrated(c) => self.shadow.calibrate(&self.models, &c),
            Action::Replay(Ok(files)) => self.start_replay(&files, &mut out),
            Action::Replay(Err(why)) => self.replay_error = Some(why),
            Action::Resized => {}
            Action::EstopNotSent => {
                self.rig.error = Some(crate::rig::ESTOP_NOT_SENT.into());
                self.session.playing = false;
            }
            Action::SocketClosed(why) => {
                self.rig.closed(&mut self.session, why);
                out.effects.push(Effect::CloseSocket);
            }
        }
        self.feed_shadow();
        if out.render {
            self.generation += 1;
        }
        out
    }

    /// A run on the twin feeds the shadow its steps ([`feed_shadow`]).
    fn feed_shadow(&mut self) {
        feed_shadow(&mut self.shadow, &mut self.shadow_build, &self.session);
    }

    /// Keep the frames coming while a simulated run plays (a run on the rig is paced by the
    /// bridge's states, `crate::rig`, not by frames).
    fn ensure(&self, out: &mut Reduced) {
        if self.session.playing && self.session.setup.plant != PlantKind::Rig {
            out.effects.push(Effect::NextFrame);
        }
    }

    /// Replay the recording of `files` with the shadow, if they are the link's (the runs
    /// pause; the link names the recording from now on).
    fn start_replay(&mut self, files: &[(String, Vec<u8>)], out: &mut Reduced) {
        use crate::replay::{refused, Recording, Replay};
        let r = match Recording::read(files) {
            Ok(r) => r,
            Err(e) => return self.replay_error = Some(e),
        };
        if let Some(why) = self.session.setup.recording.as_deref().and_then(|want| refused(want, &r)) {
            return self.replay_error = Some(why);
        }
        self.replay_error = None;
        // The page's own runs leave the charts to the recording until run again.
        self.session.playing = false;
        self.session.runs.clear();
        self.session.setup.recording = Some(r.hash.clone());
        self.shadow = Shadow::new(&self.models);
        self.replay = Some(Replay::new(r));
        out.effects.extend([Effect::ShowLink(self.current_link()), Effect::NextFrame]);
    }

    /// Open the bridge connection of itself, unless open or failed: on the rig, with the bridge's
    /// URL and token, once the page has its set (the bridge's may still be loading) and on the set
    /// the link names. By hand ([`Action::Connect`]) it connects anyway, as the controller (to arm,
    /// make the first move and e-stop); a run under another set's link is refused
    /// ([`Action::Play`]).
    fn auto_connect(&mut self, out: &mut Reduced) {
        let ready = self.session.setup.plant == PlantKind::Rig
            && !self.set_pending
            && self.session.other_set(&self.models).is_none()
            && !self.rig.url.is_empty()
            && !self.rig.token.is_empty();
        if ready && matches!(self.rig.conn, Conn::Closed(None)) {
            self.connect(out);
        }
    }

    fn connect(&mut self, out: &mut Reduced) {
        self.rig.connecting();
        out.effects.push(Effect::OpenSocket(self.rig.url.clone()));
    }

    fn restart(&mut self, setup: Setup, out: &mut Reduced) {
        self.rig.stop(&mut self.session);
        if setup.plant != self.session.setup.plant || setup.recording != self.session.setup.recording {
            // Another plant, or another recording: another session for the shadow.
            self.shadow = Shadow::new(&self.models);
            self.replay = None;
        }
        let s = &mut self.session;
        s.setup = setup;
        s.rebuild(&self.models);
        s.playing = s.error.is_none() && !s.idle();
        out.effects.push(Effect::ShowLink(self.current_link()));
        self.auto_connect(out);
        self.ensure(out);
    }

    fn play(&mut self, on: bool, out: &mut Reduced) {
        let s = &mut self.session;
        if s.setup.plant == PlantKind::Rig {
            s.playing = false;
            if !on {
                self.rig.stop(s);
            } else if self.set_pending {
                // The bridge's set may replace this one (and this playground) at any moment.
                self.rig.error = Some("the page is still asking its bridge for its model set: run again in a moment".into());
            } else if let Some(e) = s.other_set(&self.models) {
                // Never another set's run on the rig under this link's name.
                s.error = Some(e);
            } else {
                match self.rig.begin() {
                    Ok(()) => s.playing = true,
                    Err(e) => self.rig.error = Some(e),
                }
            }
            return;
        }
        if on && (s.finished() || (s.runs.is_empty() && s.error.is_none())) {
            s.rebuild(&self.models);
        }
        s.playing = on && !s.idle();
        self.ensure(out);
    }

    fn move_start(&mut self, at: [f64; 2], out: &mut Reduced) {
        let mut setup = self.session.setup.clone();
        let mut plant = self.models.surrogate_plant();
        let sols = lattice::settle_solutions(&mut |c| plant.settled_mm(c), at);
        let now = ServoCommand::new(setup.start_deg[0], setup.start_deg[1]);
        let d = |c: &ServoCommand| libm::hypot(c.servo1_deg - now.servo1_deg, c.servo3_deg - now.servo3_deg);
        match sols.iter().min_by(|a, b| d(a).total_cmp(&d(b))) {
            Some(c) => {
                setup.start_deg = [libm::round(c.servo1_deg * 100.0) / 100.0, libm::round(c.servo3_deg * 100.0) / 100.0];
                setup.actions.clear();
                setup.retarget.clear();
            }
            None => self.session.notices.push(Notice {
                key: "start".into(),
                value: format!("{:.1},{:.1} mm", at[0], at[1]),
                problem: "the surrogate's tip cannot settle there".into(),
            }),
        }
        // Unreachable, the runs restart as they were (the marker goes back).
        self.restart(setup, out);
    }

    /// One animation frame: a burst of steps; a redraw when due (at max speed at most every
    /// [`MAX_SPEED_REDRAW_MS`], and at the end of the run).
    fn frame(&mut self, now_ms: f64, gap_ms: Option<f64>, out: &mut Reduced) {
        if !self.first_frame_seen {
            // The page's first frame is the browser's to paint the page it has just built:
            // the runs start at the next one, and are timed from there.
            self.first_frame_seen = true;
            self.timing_from_next = true;
            // The page shows the runs' start already: the first redraw comes a redraw period on.
            self.last_redraw_ms = now_ms;
            out.render = false;
            out.effects.push(Effect::NextFrame);
            return;
        }
        let gap_ms = if std::mem::take(&mut self.timing_from_next) { None } else { gap_ms };
        let max_speed = self.session.setup.speed == Speed::Max;
        let redraw_due = !max_speed || now_ms - self.last_redraw_ms >= MAX_SPEED_REDRAW_MS;
        // A frame that redraws steps briefly: the render has the rest of the frame.
        let burst = if redraw_due && max_speed { BURST_MS / 8.0 } else { BURST_MS };
        let more = match self.replay.as_mut().filter(|r| !r.done()) {
            // A recording replays (the runs wait): its rows, at the page's speed.
            Some(r) => r.frame(&mut self.shadow, self.session.setup.speed, gap_ms, burst, &run_loop::now_ms),
            None => {
                // The shadow is fed inside the burst, so that its time counts in the frame's
                // budget.
                let (shadow, build) = (&mut self.shadow, &mut self.shadow_build);
                self.session.setup.plant != PlantKind::Rig && run_loop::frame(&mut self.session, gap_ms, burst, &mut |s| feed_shadow(shadow, build, s))
            }
        };
        out.render = !more || redraw_due;
        if out.render {
            self.last_redraw_ms = now_ms;
        }
        if more {
            out.effects.push(Effect::NextFrame);
        }
    }
}

/// A run on the twin feeds `shadow` the steps it has not had (each run a trial of its own:
/// `build` is the session build the current one is of).
fn feed_shadow(shadow: &mut Shadow, build: &mut u64, session: &Session) {
    if session.setup.plant != PlantKind::Twin {
        return;
    }
    let Some(run) = session.runs.first() else { return };
    if session.builds != *build {
        *build = session.builds;
        shadow.next_twin_trial();
    }
    shadow.sync_twin(run);
}

/// The arrow keys step the manual controller (shift: 5 deg), and Escape e-stops the rig; the
/// action a key asks for, if any (none while typing in a field).
pub fn key_action(page: &Page, key: &str, shift: bool, in_field: bool) -> Option<Action> {
    if key == "Escape" && page.session.setup.plant == PlantKind::Rig {
        return Some(Action::Estop);
    }
    if in_field || page.session.setup.agent != AgentKind::Manual {
        return None;
    }
    let k = if shift { 5.0 } else { 1.0 };
    match key {
        "ArrowLeft" => Some(Action::Act([-k, 0.0])),
        "ArrowRight" => Some(Action::Act([k, 0.0])),
        "ArrowUp" => Some(Action::Act([0.0, k])),
        "ArrowDown" => Some(Action::Act([0.0, -k])),
        _ => None,
    }
}

/// A view of the page for components' properties: equal while the page has not changed, so a
/// component redraws only after an action that changed what it may show. It reads the runs in
/// place: traces are never copied to be drawn.
#[derive(Clone)]
pub struct PageRef {
    page: Rc<RefCell<Page>>,
    generation: u64,
}

impl PartialEq for PageRef {
    fn eq(&self, other: &Self) -> bool {
        Rc::ptr_eq(&self.page, &other.page) && self.generation == other.generation
    }
}

impl PageRef {
    /// The page, to read while drawing.
    pub fn get(&self) -> Ref<'_, Page> {
        self.page.borrow()
    }
}

/// What the store needs from the screen: a redraw, and how to perform the effects that touch
/// the browser (the address bar, the clipboard).
pub trait Host {
    /// Draw the page again.
    fn redraw(&self);
    /// Show `link` in the address bar.
    fn show_link(&self, link: &str);
    /// Copy `text` to the clipboard (it may fail without a secure context: the link is shown
    /// anyway).
    fn copy(&self, text: &str);
}

/// The page, its socket and its frame clock: [`Store::dispatch`] is the only way in.
pub struct Store {
    page: Rc<RefCell<Page>>,
    socket: RefCell<Option<Socket>>,
    frames: RunLoop,
    host: Box<dyn Host>,
    me: std::rc::Weak<Store>,
}

impl Store {
    /// A store for `page`, drawing on `host`.
    pub fn new(page: Page, host: Box<dyn Host>) -> Rc<Store> {
        let store = Rc::new_cyclic(|me: &std::rc::Weak<Store>| Store {
            page: Rc::new(RefCell::new(page)),
            socket: RefCell::new(None),
            frames: RunLoop::default(),
            host,
            me: me.clone(),
        });
        let me = store.me.clone();
        store.frames.set_on_frame(Rc::new(move |now_ms, gap_ms| {
            if let Some(s) = me.upgrade() {
                s.dispatch(Action::Frame { now_ms, gap_ms });
            }
        }));
        store
    }

    /// The page as the screen shows it now.
    pub fn view(&self) -> PageRef {
        PageRef { generation: self.page.borrow().generation, page: self.page.clone() }
    }

    /// Apply `action`, then perform its effects, send what the rig link wrote, and redraw if
    /// the page changed.
    pub fn dispatch(&self, action: Action) {
        let mut queue = vec![action];
        let mut render = false;
        while let Some(a) = queue.pop() {
            let (reduced, outbox) = {
                let mut p = self.page.borrow_mut();
                let r = p.reduce(a);
                (r, p.rig.take_outbox())
            };
            render |= reduced.render;
            for e in reduced.effects {
                match e {
                    Effect::ShowLink(l) => self.host.show_link(&l),
                    Effect::Copy(t) => self.host.copy(&t),
                    Effect::NextFrame => self.frames.request(),
                    Effect::StopFrames => self.frames.stop(),
                    Effect::CloseSocket => drop(self.socket.borrow_mut().take()),
                    Effect::OpenSocket(url) => {
                        drop(self.socket.borrow_mut().take());
                        let me = self.me.clone();
                        let on_event = Rc::new(move |ev: SocketEvent| {
                            if let Some(s) = me.upgrade() {
                                s.dispatch(match ev {
                                    SocketEvent::Opened => Action::SocketOpened,
                                    SocketEvent::Heard(m, t) => Action::Heard(m, t),
                                    SocketEvent::Closed => Action::SocketClosed(None),
                                });
                            }
                        });
                        match Socket::open(&url, on_event) {
                            Ok(s) => *self.socket.borrow_mut() = Some(s),
                            Err(why) => queue.push(Action::SocketClosed(Some(why))),
                        }
                    }
                }
            }
            let socket = self.socket.borrow();
            for m in &outbox {
                let sent = socket.as_ref().is_some_and(|s| s.send(m));
                // An e-stop that did not go out must not read as done.
                if !sent && *m == ClientMsg::Estop {
                    queue.push(Action::EstopNotSent);
                }
            }
        }
        if render {
            self.host.redraw();
        }
    }
}
