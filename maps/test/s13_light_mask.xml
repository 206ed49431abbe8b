<rts.PhysicalGameState width="7" height="7">
  <terrain>0000000000000000000000000000000000000000000000000</terrain>
  <players>
    <rts.Player ID="0" resources="5"/>
    <rts.Player ID="1" resources="5"/>
  </players>
  <units>
    <rts.units.Unit type="Light" ID="1" player="0" x="3" y="3" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Worker" ID="2" player="1" x="0" y="0" resources="0" hitpoints="1"/>
    <rts.units.Unit type="Base" ID="3" player="1" x="1" y="0" resources="0" hitpoints="10"/>
    <rts.units.Unit type="Barracks" ID="4" player="1" x="2" y="0" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Light" ID="5" player="1" x="3" y="0" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Heavy" ID="6" player="1" x="4" y="0" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Ranged" ID="7" player="1" x="5" y="0" resources="0" hitpoints="1"/>
    <rts.units.Unit type="Worker" ID="8" player="1" x="6" y="0" resources="0" hitpoints="1"/>
    <rts.units.Unit type="Base" ID="9" player="1" x="0" y="1" resources="0" hitpoints="10"/>
    <rts.units.Unit type="Barracks" ID="10" player="1" x="1" y="1" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Light" ID="11" player="1" x="2" y="1" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Heavy" ID="12" player="1" x="3" y="1" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Ranged" ID="13" player="1" x="4" y="1" resources="0" hitpoints="1"/>
    <rts.units.Unit type="Worker" ID="14" player="1" x="5" y="1" resources="0" hitpoints="1"/>
    <rts.units.Unit type="Base" ID="15" player="1" x="6" y="1" resources="0" hitpoints="10"/>
    <rts.units.Unit type="Barracks" ID="16" player="1" x="0" y="2" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Light" ID="17" player="1" x="1" y="2" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Resource" ID="18" player="-1" x="2" y="2" resources="5" hitpoints="1"/>
    <rts.units.Unit type="Heavy" ID="19" player="1" x="3" y="2" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Ranged" ID="20" player="1" x="4" y="2" resources="0" hitpoints="1"/>
    <rts.units.Unit type="Worker" ID="21" player="1" x="5" y="2" resources="0" hitpoints="1"/>
    <rts.units.Unit type="Base" ID="22" player="1" x="6" y="2" resources="0" hitpoints="10"/>
    <rts.units.Unit type="Barracks" ID="23" player="1" x="0" y="3" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Light" ID="24" player="1" x="1" y="3" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Heavy" ID="25" player="1" x="2" y="3" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Ranged" ID="26" player="1" x="4" y="3" resources="0" hitpoints="1"/>
    <rts.units.Unit type="Worker" ID="27" player="1" x="5" y="3" resources="0" hitpoints="1"/>
    <rts.units.Unit type="Base" ID="28" player="1" x="6" y="3" resources="0" hitpoints="10"/>
    <rts.units.Unit type="Barracks" ID="29" player="1" x="0" y="4" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Light" ID="30" player="1" x="1" y="4" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Heavy" ID="31" player="1" x="2" y="4" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Ranged" ID="32" player="1" x="3" y="4" resources="0" hitpoints="1"/>
    <rts.units.Unit type="Worker" ID="33" player="0" x="4" y="4" resources="0" hitpoints="1"/>
    <rts.units.Unit type="Worker" ID="34" player="1" x="5" y="4" resources="0" hitpoints="1"/>
    <rts.units.Unit type="Base" ID="35" player="1" x="6" y="4" resources="0" hitpoints="10"/>
    <rts.units.Unit type="Barracks" ID="36" player="1" x="0" y="5" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Light" ID="37" player="1" x="1" y="5" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Heavy" ID="38" player="1" x="2" y="5" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Ranged" ID="39" player="1" x="3" y="5" resources="0" hitpoints="1"/>
    <rts.units.Unit type="Worker" ID="40" player="1" x="4" y="5" resources="0" hitpoints="1"/>
    <rts.units.Unit type="Base" ID="41" player="1" x="5" y="5" resources="0" hitpoints="10"/>
    <rts.units.Unit type="Barracks" ID="42" player="1" x="6" y="5" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Light" ID="43" player="1" x="0" y="6" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Heavy" ID="44" player="1" x="1" y="6" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Ranged" ID="45" player="1" x="2" y="6" resources="0" hitpoints="1"/>
    <rts.units.Unit type="Worker" ID="46" player="1" x="3" y="6" resources="0" hitpoints="1"/>
    <rts.units.Unit type="Base" ID="47" player="1" x="4" y="6" resources="0" hitpoints="10"/>
    <rts.units.Unit type="Barracks" ID="48" player="1" x="5" y="6" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Light" ID="49" player="1" x="6" y="6" resources="0" hitpoints="4"/>
  </units>
</rts.PhysicalGameState>
