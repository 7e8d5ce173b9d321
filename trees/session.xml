<?xml version="1.0" encoding="UTF-8"?>
<!--
  The emotion-aware condition. Wait for someone, greet them, then hold turns
  (EmotionAwareTurn, in turn.xml) until the person leaves or the turn budget
  ends. RobotConnected and PersonPresent sit first in a memory="false"
  sequence, so they are re-checked every tick and pre-empt a running turn (the
  eternal-guard idiom). On a lost link RobotConnected stops the running turn
  and holds the tree (RUNNING) until the backend reconnects, then the turns
  resume; only a link down for [runtime] reconnect_wait_s ends the session.
  It comes first: while the link is down, what the robot perceives is stale.
  LinksUp holds the tree the same way while a required bus peer ([bus]
  require_peers) is away; past [bus] peer_wait_s (or a served model away past
  [remote] away_limit_s) it fails, and the session closes with the farewell.
  Ending the loop is not a failure of the session
  (FailureIsSuccess): it closes with a SAM self-report, a last learning step
  crediting the final response, and a farewell.
-->
<root BTCPP_format="4" main_tree_to_execute="Session">
  <Include file="turn.xml"/>
  <BehaviorTree ID="Session">
    <Sequence name="session" memory="true">
      <WaitForPerson name="wait_for_person" person_id="{person_id}"/>
      <Greet name="greet"/>
      <FailureIsSuccess name="conversation">
        <Sequence name="guarded" memory="false">
          <RobotConnected name="robot_connected"/>
          <LinksUp name="links_up"/>
          <PersonPresent name="person_present"/>
          <Repeat name="turns" num_success="-1">
            <SubTree ID="EmotionAwareTurn" name="turn" response="{response}" context="{context}"/>
          </Repeat>
        </Sequence>
      </FailureIsSuccess>
      <FailureIsSuccess name="closing">
        <Sequence name="closing_guarded" memory="false">
          <RobotConnected name="still_connected"/>
          <LinksUp name="links_still_up"/>
          <PersonPresent name="still_present"/>
          <Sequence name="rate_and_learn" memory="true">
            <SelfReport name="self_report" sam="{sam}"/>
            <EstimateAffect name="final_affect" affect="{final_affect}"/>
            <Learn name="final_learn" affect="{final_affect}" response="{response}"
                   context="{context}" sam="{sam}"/>
          </Sequence>
        </Sequence>
      </FailureIsSuccess>
      <Farewell name="farewell"/>
    </Sequence>
  </BehaviorTree>
</root>
